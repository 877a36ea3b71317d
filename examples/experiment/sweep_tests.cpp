// The sweep's choice (sweep.hpp): made on held-out scores only, per method and task, and applied
// to every learning rate and width of a configuration.
#include <doctest/doctest.h>

#include <cmath>

#include "sweep.hpp"

using clam::experiment::at_point;
using clam::experiment::select_by_holdout;
using clam::experiment::sweep_grid;
using clam::experiment::SweepTrial;

TEST_CASE("the sweep picks the lowest mean held-out MSE over seeds, per method and task") {
  // Point 0 wins seed 0 but loses on the mean; on push-button point 0 wins.
  const std::vector<SweepTrial> trials = {
      {"clam-mlp", "reach-block", 0, 0, 0.10}, {"clam-mlp", "reach-block", 0, 1, 0.50},
      {"clam-mlp", "reach-block", 1, 0, 0.20}, {"clam-mlp", "reach-block", 1, 1, 0.30},
      {"clam-mlp", "push-button", 0, 0, 0.05}, {"clam-mlp", "push-button", 1, 0, 0.06},
      {"vpt", "reach-block", 0, 0, 0.40},      {"vpt", "reach-block", 2, 0, 0.30},
  };
  const auto c = select_by_holdout(trials);
  CHECK(c.size() == 3);
  CHECK(c.at({"clam-mlp", "reach-block"}) == 1);
  CHECK(c.at({"clam-mlp", "push-button"}) == 0);
  CHECK(c.at({"vpt", "reach-block"}) == 2);
}

TEST_CASE("a trial without a held-out score is refused, naming it") {
  const std::vector<SweepTrial> trials = {{"vpt", "hopper", 3, 1, NAN}};
  CHECK_THROWS_WITH_AS(select_by_holdout(trials), doctest::Contains("vpt on hopper (point 3, seed 1)"), std::runtime_error);
}

TEST_CASE("a grid point scales every learning rate and sets every width") {
  const auto grid = sweep_grid();
  REQUIRE(grid.size() == 6);
  bool has_default = false;
  for (const auto& p : grid) has_default = has_default || (p.lr_scale == 1.0 && p.width == 256);
  CHECK(has_default);
  clam::MethodConfig base;
  const auto c = at_point(base, {3.0, 128});
  CHECK(c.lam_lr == doctest::Approx(3 * base.lam_lr));
  CHECK(c.decoder_lr == doctest::Approx(3 * base.decoder_lr));
  CHECK(c.policy_lr == doctest::Approx(3 * base.policy_lr));
  for (const auto* h : {&c.sizes.idm_hidden, &c.sizes.fdm_hidden, &c.sizes.policy_hidden, &c.sizes.decoder_hidden})
    CHECK(*h == std::vector<clam::Index>{128, 128});
  CHECK(c.sizes.decoder_embedding == 64);
  CHECK(c.sizes.policy_embedding == 64);
  CHECK(grid[1].label().find(',') == std::string::npos);  // a CSV field
}
