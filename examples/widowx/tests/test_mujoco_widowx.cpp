// The MuJoCo arm behind RobotInterface: same kinematics, observation layout, action convention and
// safety limits as the real WidowX driver.
#include "clam_widowx/demo_task.hpp"
#include "clam_widowx/mujoco_widowx.hpp"

#include <doctest/doctest.h>

#include <random>

using namespace clam::robot;
using clam::widowx::ArmCommand;
using clam::widowx::MujocoWidowX;
using clam::widowx::MujocoWidowXConfig;

namespace {

MujocoWidowXConfig config() {
  MujocoWidowXConfig c;
  c.home = clam::widowx::demo::home_pose();
  c.start = clam::widowx::demo::home_pose();
  return c;
}

Action action(double dx, double dy, double dz, double dr = 0, double dp = 0, double dyaw = 0, double g = 1.0) {
  Action a(wx250s_action_size);
  a << dx, dy, dz, dr, dp, dyaw, g;
  return a;
}

// Every commanded goal inside the limits with margin, and no step above max_joint_step.
void check_goal_log(const MujocoWidowX& arm) {
  const auto& L = arm.limiter();
  const double step = arm.config().safety.max_joint_step;
  const auto& log = arm.goal_log();
  REQUIRE_FALSE(log.empty());
  for (std::size_t k = 0; k < log.size(); ++k) {
    CAPTURE(k);
    CHECK(L.contains(Eigen::VectorXd(log[k].q), 1e-9));
    CHECK(log[k].gripper >= 0.0);
    CHECK(log[k].gripper <= 1.0);
    if (k > 0) CHECK((log[k].q - log[k - 1].q).cwiseAbs().maxCoeff() <= step + 1.01 / ticks_per_rad);
  }
}

}  // namespace

TEST_CASE("the MuJoCo arm's kinematics is the driver's wx250s chain") {
  MujocoWidowX arm(config());
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (int k = 0; k < 50; ++k) {
    Joints6 q = clam::widowx::demo::home_pose();
    for (int i = 0; i < 6; ++i) q[i] += u(rng);
    q = Joints6(arm.limiter().limit(q));
    arm.teleport(q, 0.5);
    const Pose mj = arm.site_pose(), drv = arm.kinematics().forward(arm.last_goal());
    CHECK((mj.position - drv.position).norm() < 1e-9);
    CHECK((mj.rotation - drv.rotation).norm() < 1e-9);
  }
}

TEST_CASE("observation layout matches the driver's observe()") {
  MujocoWidowX arm(config());
  const Observation o = arm.reset();
  CHECK(o.joint_positions.size() == 6);
  CHECK(o.joint_velocities.size() == 6);
  const Eigen::VectorXd v = o.to_vector();
  REQUIRE(v.size() == Observation::vector_size(6));
  CHECK(v.size() == 19);
  for (int j = 0; j < 6; ++j) CHECK(v[j] == doctest::Approx(clam::widowx::demo::home_pose()[j]).epsilon(0.03));
  CHECK(v[12] == o.gripper);
  CHECK(o.gripper > 0.9);  // reset opens the gripper
  const Pose p = arm.kinematics().forward(Joints6(o.joint_positions));
  CHECK((o.ee_position - p.position).norm() < 1e-6);
  CHECK((rotation_from_rpy(o.ee_rpy) - p.rotation).norm() < 1e-6);
  CHECK(arm.name() == "mujoco-wx250s");
}

TEST_CASE("the 7-D action convention: translation, rotation R(d) * R, absolute gripper") {
  MujocoWidowX arm(config());
  Observation o0 = arm.reset();
  // +2 cm in x, then hold: the end effector follows, orientation kept.
  arm.apply_action(action(0.02, 0, 0));
  for (int i = 0; i < 4; ++i) arm.apply_action(action(0, 0, 0));
  Observation o1 = arm.observe();
  CHECK((o1.ee_position - o0.ee_position - Eigen::Vector3d(0.02, 0, 0)).norm() < 0.003);
  CHECK(rotation_log(rotation_from_rpy(o1.ee_rpy) * rotation_from_rpy(o0.ee_rpy).transpose()).norm() < 0.01);
  // A rotation delta about the base axes: R_new = R(d) * R_old.
  const Eigen::Vector3d d(0.1, -0.08, 0.12);
  arm.apply_action(action(0, 0, 0, d.x(), d.y(), d.z()));
  for (int i = 0; i < 4; ++i) arm.apply_action(action(0, 0, 0));
  Observation o2 = arm.observe();
  const Eigen::Matrix3d expect = rotation_from_rpy(d) * rotation_from_rpy(o1.ee_rpy);
  CHECK(rotation_log(rotation_from_rpy(o2.ee_rpy) * expect.transpose()).norm() < 0.02);
  CHECK((o2.ee_position - o1.ee_position).norm() < 0.003);
  // Gripper 0 closes, 1 opens (absolute).
  for (int i = 0; i < 3; ++i) arm.apply_action(action(0, 0, 0, 0, 0, 0, 0.0));
  CHECK(arm.observe().gripper < 0.1);
  for (int i = 0; i < 3; ++i) arm.apply_action(action(0, 0, 0, 0, 0, 0, 1.0));
  CHECK(arm.observe().gripper > 0.9);
  check_goal_log(arm);
}

TEST_CASE("huge and hostile actions: clamped like the driver, nothing out of limits commanded") {
  MujocoWidowX arm(config());
  arm.reset();
  arm.clear_goal_log();
  const SafetyConfig& S = arm.config().safety;
  // Into the table, far out, spinning: every command scaled to the per-command limits.
  for (int i = 0; i < 40; ++i) {
    const Action a = i < 20 ? action(0.0, 0.0, -1.0, 0, 0, 0, 5.0) : action(2.0, 1.5, 0.0, 3.0, -3.0, 3.0, -4.0);
    const ArmCommand c = arm.preview_action(a);
    CHECK(c.translation.norm() <= S.max_action_translation + 1e-12);
    CHECK(c.rotation.norm() <= S.max_action_rotation + 1e-12);
    CHECK(c.gripper >= 0.0);
    CHECK(c.gripper <= 1.0);
    arm.apply_action(a);
    CHECK(arm.last_goal() == c.goal);  // what was previewed is what was commanded
    const Eigen::Vector3d p = arm.kinematics().forward(arm.last_goal()).position;
    CHECK(S.workspace.violation(p) < 1e-9);
    CHECK(arm.observe().ee_position.z() > S.workspace.min.z() - 0.01);  // never pushed into the table
  }
  check_goal_log(arm);
  // NaN is refused with nothing commanded.
  const std::size_t n = arm.goal_log().size();
  Action bad = action(0, 0, 0);
  bad[4] = std::nan("");
  CHECK_THROWS_AS(arm.apply_action(bad), SafetyViolation);
  CHECK(arm.goal_log().size() == n);
  // Torque off: refused until reset().
  arm.disable_torque();
  CHECK_THROWS_AS(arm.apply_action(action(0, 0, 0)), RobotFault);
}

TEST_CASE("reset streams to home within the step limit; the demo expert reaches its target") {
  MujocoWidowXConfig c = config();
  c.start << 0.5, 0.2, -0.3, 0.3, 0.2, -0.4;
  MujocoWidowX arm(c);
  CHECK_THROWS_AS(arm.apply_action(action(0, 0, 0)), RobotFault);  // torque off until reset()
  const Observation o = arm.reset();
  CHECK((Joints6(o.joint_positions) - c.home).cwiseAbs().maxCoeff() <= c.home_tolerance + 1e-9);
  check_goal_log(arm);
  const clam::widowx::demo::ReachExpert expert;
  for (int t = 0; t < 30; ++t) arm.apply_action(expert.act(arm.observe()));
  CHECK((arm.observe().ee_position - clam::widowx::demo::reach_target()).norm() < clam::widowx::demo::reach_radius);
  check_goal_log(arm);
}
