// The coverage measurement of clam-experiment (coverage.hpp) on hand-made sets whose answer is
// known by hand.
#include <doctest/doctest.h>

#include <cmath>

#include "coverage.hpp"

using clam::Index;
using clam::Mat;
using clam::Normalizer;
using clam::Vec;
using clam::experiment::nearest_neighbour_coverage;

namespace {
Mat<float> points(std::initializer_list<std::pair<float, float>> xy) {
  Mat<float> m(2, Index(xy.size()));
  Index j = 0;
  for (auto [x, y] : xy) {
    m(0, j) = x;
    m(1, j++) = y;
  }
  return m;
}
Normalizer<float> zscore(float m0, float m1, float s0, float s1) {
  Vec<float> mean(2), sd(2);
  mean << m0, m1;
  sd << s0, s1;
  return Normalizer<float>(mean, sd);
}
}  // namespace

TEST_CASE("coverage: nearest neighbours by hand, RMS over features of the z-scored difference") {
  const Mat<float> refs = points({{0, 0}, {10, 0}});
  // Nearest-neighbour distances: 0.1 / sqrt 2, 5 / sqrt 2, 0.3 / sqrt 2 = 0.0707, 3.536, 0.212.
  const Mat<float> expert = points({{0.1f, 0}, {5, 0}, {10, 0.3f}});
  const auto c = nearest_neighbour_coverage(expert, refs, zscore(0, 0, 1, 1), 0.25);
  CHECK(c.fraction_within == doctest::Approx(2.0 / 3.0));
  CHECK(c.median_nn == doctest::Approx(0.3 / std::sqrt(2.0)));
  CHECK(c.queries == 3);
  CHECK(c.references == 2);
  CHECK(c.radius == 0.25);
  // The mean cancels; a deviation of 2 on the first feature halves distances along it.
  const auto s = nearest_neighbour_coverage(expert, refs, zscore(3, -7, 2, 1), 0.25);
  CHECK(s.median_nn == doctest::Approx(0.3 / std::sqrt(2.0)));  // (10, 0.3): along the second feature only
  CHECK(nearest_neighbour_coverage(expert, refs, zscore(0, 0, 20, 1), 0.25).fraction_within == doctest::Approx(1.0));  // 5/20/sqrt2 = 0.18
  // Radius 0: only exact copies count; an even count takes the mean of the middle two.
  const auto e = nearest_neighbour_coverage(points({{0, 0}, {10, 0}, {0, 1}, {0, 3}}), refs, zscore(0, 0, 1, 1), 0.0);
  CHECK(e.fraction_within == doctest::Approx(0.5));
  CHECK(e.median_nn == doctest::Approx(0.5 * (0.0 + 1.0 / std::sqrt(2.0))));
}

TEST_CASE("coverage: a seeded subset of the queries, and errors") {
  Mat<float> expert(2, 200), refs = points({{0, 0}});
  for (Index j = 0; j < 200; ++j) {
    expert(0, j) = j < 100 ? 0.0f : 100.0f;  // half on the reference point, half far away
    expert(1, j) = 0.0f;
  }
  const auto a = nearest_neighbour_coverage(expert, refs, zscore(0, 0, 1, 1), 0.5, 50, 7);
  const auto b = nearest_neighbour_coverage(expert, refs, zscore(0, 0, 1, 1), 0.5, 50, 7);
  CHECK(a.queries == 50);
  CHECK(a.fraction_within == b.fraction_within);
  CHECK(a.fraction_within > 0.2);
  CHECK(a.fraction_within < 0.8);
  CHECK(nearest_neighbour_coverage(expert, refs, zscore(0, 0, 1, 1), 0.5).fraction_within == doctest::Approx(0.5));
  CHECK_THROWS_AS(nearest_neighbour_coverage(Mat<float>(3, 2), refs, zscore(0, 0, 1, 1), 0.5), clam::ShapeError);
  CHECK_THROWS_AS(nearest_neighbour_coverage(expert, Mat<float>(2, 0), zscore(0, 0, 1, 1), 0.5), clam::DataError);
  CHECK_THROWS_AS(nearest_neighbour_coverage(expert, refs, zscore(0, 0, 1, 1), -1.0), clam::ConfigError);
}
