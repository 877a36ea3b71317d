// wx250s forward kinematics, Jacobian and damped-least-squares IK.
#include <clam/robot/arm/wx250s_kinematics.hpp>

#include <doctest/doctest.h>

#include <random>

using namespace clam::robot;

namespace {
Joints6 random_q(std::mt19937_64& rng, const Wx250sKinematics& k, double margin) {
  Joints6 q;
  for (int i = 0; i < 6; ++i)
    q[i] = std::uniform_real_distribution<double>(k.lower_limits()[i] + margin, k.upper_limits()[i] - margin)(rng);
  return q;
}
double rot_dist(const Eigen::Matrix3d& a, const Eigen::Matrix3d& b) { return rotation_log(a * b.transpose()).norm(); }
}  // namespace

TEST_CASE("FK: home pose (all joints zero)") {
  const Wx250sKinematics k;
  const Pose p = k.forward(Joints6::Zero());
  CHECK(p.position.x() == doctest::Approx(0.458325).epsilon(1e-12));
  CHECK(p.position.y() == doctest::Approx(0.0).epsilon(1e-12));
  CHECK(p.position.z() == doctest::Approx(0.360650).epsilon(1e-12));
  CHECK(rot_dist(p.rotation, Eigen::Matrix3d::Identity()) < 1e-12);
}

TEST_CASE("FK: hand-computed poses") {
  const Wx250sKinematics k;
  SUBCASE("waist +90 deg turns the arm to +y") {
    Joints6 q = Joints6::Zero();
    q[0] = pi / 2;
    const Pose p = k.forward(q);
    CHECK(p.position.x() == doctest::Approx(0.0).epsilon(1e-12));
    CHECK(p.position.y() == doctest::Approx(0.458325));
    CHECK(p.position.z() == doctest::Approx(0.360650));
  }
  SUBCASE("elbow -90 deg points the forearm straight up") {
    Joints6 q = Joints6::Zero();
    q[2] = -pi / 2;
    const Pose p = k.forward(q);
    CHECK(p.position.x() == doctest::Approx(0.04975));
    CHECK(p.position.z() == doctest::Approx(0.360650 + 0.175 + 0.075 + 0.065 + 0.093575));
  }
  SUBCASE("wrist_angle +90 deg points the gripper down") {
    Joints6 q = Joints6::Zero();
    q[4] = pi / 2;
    const Pose p = k.forward(q);
    CHECK(p.position.x() == doctest::Approx(0.04975 + 0.175 + 0.075));
    CHECK(p.position.z() == doctest::Approx(0.360650 - 0.065 - 0.093575));
    CHECK(rpy_from_rotation(p.rotation).y() == doctest::Approx(pi / 2));
  }
  SUBCASE("rolls do not move a point on the roll axis") {
    Joints6 q = Joints6::Zero();
    q[3] = 1.0;
    q[5] = -0.7;
    CHECK((k.forward(q).position - k.forward(Joints6::Zero()).position).norm() < 1e-12);
  }
}

TEST_CASE("Jacobian matches finite differences") {
  const Wx250sKinematics k;
  std::mt19937_64 rng(3);
  for (int n = 0; n < 50; ++n) {
    const Joints6 q = random_q(rng, k, 0.0);
    const auto J = k.jacobian(q);
    const Pose p0 = k.forward(q);
    const double h = 1e-6;
    for (int i = 0; i < 6; ++i) {
      Joints6 qh = q;
      qh[i] += h;
      const Pose p1 = k.forward(qh);
      const Eigen::Vector3d dv = (p1.position - p0.position) / h;
      const Eigen::Vector3d dw = rotation_log(p1.rotation * p0.rotation.transpose()) / h;
      CHECK((dv - J.block<3, 1>(0, i)).norm() < 1e-5);
      CHECK((dw - J.block<3, 1>(3, i)).norm() < 1e-5);
    }
  }
}

TEST_CASE("rpy round trip") {
  std::mt19937_64 rng(11);
  for (int n = 0; n < 200; ++n) {
    const Eigen::Vector3d rpy(std::uniform_real_distribution<double>(-3.1, 3.1)(rng), std::uniform_real_distribution<double>(-1.5, 1.5)(rng),
                              std::uniform_real_distribution<double>(-3.1, 3.1)(rng));
    CHECK((rpy_from_rotation(rotation_from_rpy(rpy)) - rpy).norm() < 1e-9);
  }
  // gimbal lock still gives a rotation that reproduces the matrix
  const Eigen::Matrix3d R = rotation_from_rpy({0.3, pi / 2, -0.2});
  CHECK(rot_dist(rotation_from_rpy(rpy_from_rotation(R)), R) < 1e-7);  // asin near 1: ~sqrt(eps)
}

TEST_CASE("IK round trip: FK(q) -> IK from a perturbed start -> same pose") {
  const Wx250sKinematics k;
  std::mt19937_64 rng(1234);
  IkOptions opt;
  opt.max_iterations = 200;
  int converged = 0;
  const int trials = 200;
  double worst_p = 0, worst_r = 0;
  for (int n = 0; n < trials; ++n) {
    const Joints6 q = random_q(rng, k, 0.2);
    const Pose target = k.forward(q);
    Joints6 start = q;
    for (int i = 0; i < 6; ++i) start[i] += std::normal_distribution<double>(0.0, 0.15)(rng);
    const IkResult r = k.inverse(target, start, opt);
    const Pose got = k.forward(r.q);
    if (r.converged) {
      ++converged;
      worst_p = std::max(worst_p, (got.position - target.position).norm());
      worst_r = std::max(worst_r, rot_dist(got.rotation, target.rotation));
      CHECK(((r.q.array() >= k.lower_limits().array()) && (r.q.array() <= k.upper_limits().array())).all());
    }
    CHECK(r.position_error == doctest::Approx((got.position - target.position).norm()).epsilon(1e-9));
  }
  MESSAGE("IK converged " << converged << "/" << trials << ", worst residual " << worst_p << " m, " << worst_r << " rad");
  CHECK(converged >= trials * 95 / 100);
  CHECK(worst_p <= 1e-5);
  CHECK(worst_r <= 1e-4);
}

TEST_CASE("IK: small Cartesian steps from home (the 5 Hz control case) converge in a few iterations") {
  const Wx250sKinematics k;
  Joints6 q = Joints6::Zero();
  q[1] = -0.5;
  q[2] = 0.6;
  q[4] = 0.5;
  Pose target = k.forward(q);
  for (int step = 0; step < 50; ++step) {
    target.position += Eigen::Vector3d(0.002, 0.003, -0.001);
    const IkResult r = k.inverse(target, q);
    REQUIRE(r.converged);
    CHECK(r.iterations <= 10);
    q = r.q;
  }
}

TEST_CASE("IK: an unreachable target returns the best effort, not converged, inside the limits") {
  const Wx250sKinematics k;
  Pose far;
  far.position = {2.0, 0.0, 0.3};
  const IkResult r = k.inverse(far, Joints6::Zero());
  CHECK_FALSE(r.converged);
  CHECK(r.q.allFinite());
  CHECK(((r.q.array() >= k.lower_limits().array()) && (r.q.array() <= k.upper_limits().array())).all());
  CHECK(r.position_error > 1.0);
}
