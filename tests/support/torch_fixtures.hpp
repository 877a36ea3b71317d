#pragma once
// Reading the PyTorch reference fixtures (tests/fixtures/<dir>/<case>.<tensor>.npy, float64,
// C order, listed in <dir>/manifest.txt) and comparing clam's results with them. Used by
// tests/nn/torch_reference.cpp (dir "torch") and tests/nn/image_torch_reference.cpp
// ("torch_images"). Include in exactly one source file of a test executable.
//
// Layouts: a row-major (..., features) array is byte for byte our column-major (features, columns)
// matrix, so activations are mapped without reordering. Parameters are PyTorch state_dict names:
// 1-D tensors are our (n, 1) columns, 2-D row-major (rows, cols) tensors are transposed into our
// column-major (rows, cols), and 4-D (Cout, Cin, k, k) convolution weights are reordered into
// Conv2d's (Cout, k*k*Cin).
#include <clam/clam.hpp>
#include <clam/nn/conv2d.hpp>
#include <doctest/doctest.h>
#include <xtensor/xarray.hpp>
#include <xtensor/xnpy.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <set>
#include <string>
#include "support/test_data_dir.hpp"

namespace torchfx {

using clam::Index;
using M = clam::Mat<double>;

class Fixtures {
 public:
  explicit Fixtures(std::string dir) : dir_(std::string(CLAM_TEST_DATA_DIR) + "/" + std::move(dir)) {}
  double worst_rel() const { return worst_rel_; }
  double worst_abs() const { return worst_abs_; }

  xt::xarray<double> load(const std::string& c, const std::string& tensor) const {
    const std::string p = dir_ + "/" + c + "." + tensor + ".npy";
    INFO("fixture " << p);
    REQUIRE(std::filesystem::exists(p));
    return xt::load_npy<double>(p);
  }
  // A row-major (..., features) array as our column-major (features, columns) matrix: same bytes.
  M load_cols(const std::string& c, const std::string& tensor, Index features) const {
    const auto a = load(c, tensor);
    REQUIRE(a.dimension() >= 1);
    REQUIRE(static_cast<Index>(a.shape().back()) == features);
    const Index cols = static_cast<Index>(a.size()) / features;
    return Eigen::Map<const M>(a.data(), features, cols);
  }
  // The whole array as one column (an NHWC image batch of B images is then reshaped by the caller).
  M load_flat(const std::string& c, const std::string& tensor, Index rows) const {
    const auto a = load(c, tensor);
    REQUIRE(static_cast<Index>(a.size()) % rows == 0);
    return Eigen::Map<const M>(a.data(), rows, static_cast<Index>(a.size()) / rows);
  }

  // Largest |ours - ref|, and that relative to max(1, max |ref|); both are recorded.
  void expect_close(const std::string& what, const M& ours, const M& ref, double tol) {
    INFO(what << ": ours " << ours.rows() << "x" << ours.cols() << ", reference " << ref.rows() << "x" << ref.cols());
    REQUIRE(ours.rows() == ref.rows());
    REQUIRE(ours.cols() == ref.cols());
    REQUIRE(ours.allFinite());
    double diff = 0, scale = 1;
    for (Index i = 0; i < ours.size(); ++i) {
      diff = std::max(diff, std::abs(ours.data()[i] - ref.data()[i]));
      scale = std::max(scale, std::abs(ref.data()[i]));
    }
    const double rel = diff / scale;
    std::printf("torch %-52s max abs diff %.2e  rel err %.2e\n", what.c_str(), diff, rel);
    worst_rel_ = std::max(worst_rel_, rel);
    worst_abs_ = std::max(worst_abs_, diff);
    CHECK(rel < tol);
  }

  // The parameter names the fixture holds for a case (from manifest.txt), minus the given
  // non-parameter tensors (inputs, outputs, masks) and the gradients.
  std::set<std::string> param_names(const std::string& c, const std::set<std::string>& not_params) const {
    std::ifstream f(dir_ + "/manifest.txt");
    REQUIRE(f.good());
    std::set<std::string> names;
    std::string line;
    const std::string prefix = c + ".";
    while (std::getline(f, line)) {
      if (line.empty() || line[0] == '#') continue;
      const std::string file = line.substr(0, line.find(' '));
      if (file.rfind(prefix, 0) != 0) continue;
      std::string t = file.substr(prefix.size(), file.size() - prefix.size() - 4);  // strip ".npy"
      if (t.rfind("grad_", 0) == 0 || not_params.count(t)) continue;
      names.insert(t);
    }
    return names;
  }

  // Copies the fixture's state_dict into our parameter set, by name (the name sets must agree).
  void load_state(const std::string& c, clam::ParameterSet<double>& params, const std::set<std::string>& not_params) const {
    std::set<std::string> ours;
    for (const auto& e : params.entries()) ours.insert(e.name);
    CHECK(ours == param_names(c, not_params));
    for (const auto& e : params.entries()) {
      INFO(c << "." << e.name);
      Eigen::Map<M> dst(params.values() + e.offset, e.rows, e.cols);
      dst = to_ours(load(c, e.name), e.rows, e.cols);
    }
  }
  void expect_param_grads(const std::string& c, const clam::ParameterSet<double>& params, double tol) {
    for (const auto& e : params.entries())
      expect_close(c + " d/d " + e.name, Eigen::Map<const M>(params.grads() + e.offset, e.rows, e.cols),
                   to_ours(load(c, "grad_" + e.name), e.rows, e.cols), tol);
  }

 private:
  static M to_ours(const xt::xarray<double>& a, Index rows, Index cols) {
    M m(rows, cols);
    if (a.dimension() == 4) {  // (Cout, Cin, k, k) convolution weight
      REQUIRE(static_cast<Index>(a.shape()[0]) == rows);
      REQUIRE(a.shape()[2] == a.shape()[3]);
      const Index cin = static_cast<Index>(a.shape()[1]), k = static_cast<Index>(a.shape()[2]);
      REQUIRE(k * k * cin == cols);
      clam::Conv2d<double>::from_torch_weight(a.data(), rows, cin, k, m);
    } else if (a.dimension() == 2) {
      REQUIRE(static_cast<Index>(a.shape()[0]) == rows);
      REQUIRE(static_cast<Index>(a.shape()[1]) == cols);
      for (Index i = 0; i < rows; ++i)
        for (Index j = 0; j < cols; ++j) m(i, j) = a(static_cast<std::size_t>(i), static_cast<std::size_t>(j));
    } else {
      REQUIRE(a.dimension() == 1);
      REQUIRE(static_cast<Index>(a.size()) == rows);
      REQUIRE(cols == 1);
      for (Index i = 0; i < rows; ++i) m(i, 0) = a(static_cast<std::size_t>(i));
    }
    return m;
  }
  std::string dir_;
  double worst_rel_ = 0, worst_abs_ = 0;
};

}  // namespace torchfx
