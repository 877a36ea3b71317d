#pragma once
// How much of the expert's state space a data set covers (issue 13, "Data regimes that test the
// claim"): for every expert observation, the distance to its nearest observation in the set, in
// states z-scored with given statistics (D_unlabeled's, as every method normalises), as the
// root mean square over features, sqrt(mean_k ((x_k - y_k) / std_k)^2), so one radius means the
// same for 11 or 20 state features. Reported: the fraction of expert observations within
// `radius` of the set and the median nearest-neighbour distance. Brute force (every pair, as
// one matrix product per block of queries); an optional cap on the expert observations draws a
// seeded subset.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <numeric>
#include <vector>

#include <clam/core/error.hpp>
#include <clam/core/rng.hpp>
#include <clam/core/tensor.hpp>
#include <clam/data/normalizer.hpp>

namespace clam::experiment {

struct Coverage {
  double fraction_within = 0;  // expert observations whose nearest neighbour is within radius
  double radius = 0;           // in RMS z-score units
  double median_nn = 0;        // median nearest-neighbour distance, same units
  Index queries = 0;           // expert observations measured (all, or the seeded subset)
  Index references = 0;        // observations of the set searched
};

// queries, references: (dim, n) state observations (columns); norm: the z-scoring (dim entries).
// max_queries > 0 and fewer than the queries: a draw of that many, seeded by `seed`.
inline Coverage nearest_neighbour_coverage(const Mat<float>& queries, const Mat<float>& references, const Normalizer<float>& norm,
                                           double radius, Index max_queries = 0, std::uint64_t seed = 0) {
  const Index D = queries.rows();
  if (D == 0 || references.rows() != D || norm.dim() != D)
    throw ShapeError("nearest_neighbour_coverage: queries have " + std::to_string(D) + " features, references " +
                     std::to_string(references.rows()) + ", the normaliser " + std::to_string(norm.dim()));
  if (queries.cols() == 0 || references.cols() == 0) throw DataError("nearest_neighbour_coverage: no observations to compare");
  if (!(radius >= 0) || !std::isfinite(radius)) throw ConfigError("nearest_neighbour_coverage: radius must be finite and >= 0");
  std::vector<Index> pick(static_cast<std::size_t>(queries.cols()));
  std::iota(pick.begin(), pick.end(), Index(0));
  if (max_queries > 0 && max_queries < queries.cols()) {  // partial Fisher-Yates: a seeded subset
    Rng rng(seed);
    for (Index i = 0; i < max_queries; ++i) {
      const Index j = i + static_cast<Index>(rng.below(static_cast<std::uint64_t>(queries.cols() - i)));
      std::swap(pick[static_cast<std::size_t>(i)], pick[static_cast<std::size_t>(j)]);
    }
    pick.resize(static_cast<std::size_t>(max_queries));
  }
  // z-scored, in double, divided by sqrt(D) so squared distances are already means over features.
  const double scale = 1.0 / std::sqrt(double(D));
  auto zscore = [&](const Mat<float>& x, const std::vector<Index>* cols) {
    const Index n = cols ? Index(cols->size()) : x.cols();
    Eigen::MatrixXd z(D, n);
    for (Index j = 0; j < n; ++j) {
      const Index src = cols ? (*cols)[static_cast<std::size_t>(j)] : j;
      for (Index k = 0; k < D; ++k) z(k, j) = (double(x(k, src)) - double(norm.mean()(k))) / double(norm.stddev()(k)) * scale;
    }
    return z;
  };
  const Eigen::MatrixXd q = zscore(queries, &pick), r = zscore(references, nullptr);
  const Eigen::VectorXd r2 = r.colwise().squaredNorm().transpose();
  std::vector<double> nn(static_cast<std::size_t>(q.cols()));
  constexpr Index kBlock = 64;  // |q - r|^2 = |q|^2 + |r|^2 - 2 q.r for a block of queries at once
  Eigen::MatrixXd dots;
  for (Index b = 0; b < q.cols(); b += kBlock) {
    const Index n = std::min(kBlock, q.cols() - b);
    dots.noalias() = r.transpose() * q.middleCols(b, n);
    for (Index j = 0; j < n; ++j) {
      const double q2 = q.col(b + j).squaredNorm();
      double best = std::numeric_limits<double>::infinity();
      for (Index i = 0; i < r.cols(); ++i) best = std::min(best, q2 + r2(i) - 2.0 * dots(i, j));
      nn[static_cast<std::size_t>(b + j)] = std::sqrt(std::max(0.0, best));
    }
  }
  Coverage c;
  c.radius = radius;
  c.queries = q.cols();
  c.references = r.cols();
  c.fraction_within = double(std::count_if(nn.begin(), nn.end(), [&](double d) { return d <= radius; })) / double(nn.size());
  const std::size_t mid = nn.size() / 2;
  std::nth_element(nn.begin(), nn.begin() + static_cast<std::ptrdiff_t>(mid), nn.end());
  c.median_nn = nn[mid];
  if (nn.size() % 2 == 0) c.median_nn = 0.5 * (c.median_nn + *std::max_element(nn.begin(), nn.begin() + static_cast<std::ptrdiff_t>(mid)));
  return c;
}

}  // namespace clam::experiment
