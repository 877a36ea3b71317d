// Safety building blocks: joint limiter, workspace, watchdog, rate loop, signal guard; tick maths.
#include <clam/robot/rate_loop.hpp>
#include <clam/robot/safety.hpp>
#include <clam/robot/arm/wx250s_model.hpp>

#include <doctest/doctest.h>

#include <csignal>
#include <thread>

using namespace clam::robot;
using namespace std::chrono_literals;

namespace {
JointLimiter make_limiter(LimitPolicy policy) {
  Eigen::VectorXd lo(3), hi(3);
  lo << -1.0, -2.0, -0.5;
  hi << 1.0, 2.0, 0.5;
  return JointLimiter({"a", "b", "c"}, lo, hi, 0.1, 0.2, policy);
}
}  // namespace

TEST_CASE("ticks <-> radians") {
  CHECK(ticks_to_rad(2048) == 0.0);
  CHECK(ticks_to_rad(3072) == doctest::Approx(pi / 2));
  CHECK(ticks_to_rad(0) == doctest::Approx(-pi));
  CHECK(rad_to_ticks(0.0) == 2048);
  CHECK(rad_to_ticks(-pi / 2) == 1024);
  for (std::int32_t t = 0; t < 4096; t += 7) CHECK(rad_to_ticks(ticks_to_rad(t)) == t);
  CHECK_THROWS_AS(rad_to_ticks(std::nan("")), SafetyViolation);
  CHECK_THROWS_AS(rad_to_ticks(1e12), SafetyViolation);
  CHECK(wx250s_servo_name(3) == "shoulder_shadow");
  CHECK(wx250s_servo_name(9) == "gripper");
}

TEST_CASE("JointLimiter: clamp policy") {
  const auto L = make_limiter(LimitPolicy::clamp);
  Eigen::VectorXd q(3);
  q << 5.0, -5.0, 0.0;
  const Eigen::VectorXd c = L.limit(q);
  CHECK(c[0] == doctest::Approx(0.9));  // margin 0.1 inside
  CHECK(c[1] == doctest::Approx(-1.9));
  CHECK(c[2] == 0.0);
  CHECK(L.contains(c));
  CHECK_FALSE(L.contains(q));
}

TEST_CASE("JointLimiter: refuse policy names the joint and the limit") {
  const auto L = make_limiter(LimitPolicy::refuse);
  Eigen::VectorXd q(3);
  q << 0.0, 0.0, 0.45;  // inside the hardware limit, outside the margin
  try {
    L.limit(q);
    FAIL("not refused");
  } catch (const SafetyViolation& e) {
    const std::string w = e.what();
    CHECK(w.find("joint c") != std::string::npos);
    CHECK(w.find("0.45") != std::string::npos);
    CHECK(w.find("0.4") != std::string::npos);
  }
}

TEST_CASE("JointLimiter: NaN, inf and wrong sizes are always refused") {
  const auto L = make_limiter(LimitPolicy::clamp);
  Eigen::VectorXd q(3);
  q << 0.0, std::nan(""), 0.0;
  CHECK_THROWS_AS(L.limit(q), SafetyViolation);
  q << 0.0, std::numeric_limits<double>::infinity(), 0.0;
  CHECK_THROWS_AS(L.limit(q), SafetyViolation);
  CHECK_THROWS_AS(L.limit(Eigen::VectorXd::Zero(2)), SafetyViolation);
}

TEST_CASE("JointLimiter: step bound keeps the direction") {
  const auto L = make_limiter(LimitPolicy::clamp);
  Eigen::VectorXd prev = Eigen::VectorXd::Zero(3), goal(3);
  goal << 0.8, -0.4, 0.0;
  const Eigen::VectorXd s = L.step(prev, goal);
  CHECK((s - prev).cwiseAbs().maxCoeff() == doctest::Approx(0.2));
  CHECK(s[0] / s[1] == doctest::Approx(goal[0] / goal[1]));
  CHECK(L.step(prev, goal, 0.05).cwiseAbs().maxCoeff() == doctest::Approx(0.05));
  CHECK(L.step(prev, goal, 10.0).cwiseAbs().maxCoeff() == doctest::Approx(0.2));  // never above max_step
  Eigen::VectorXd small(3);
  small << 0.1, 0.0, -0.1;
  CHECK(L.step(prev, small) == small);
}

TEST_CASE("JointLimiter: per-joint step bounds (a slower servo) scale the whole move, direction kept") {
  auto L = make_limiter(LimitPolicy::clamp);
  Eigen::VectorXd bounds(3);
  bounds << 0.2, 0.05, 1.0;  // the last is capped at max_step 0.2
  L.set_step_bounds(bounds);
  CHECK(L.step_bounds()[2] == doctest::Approx(0.2));
  Eigen::VectorXd prev = Eigen::VectorXd::Zero(3), goal(3);
  goal << 0.4, -0.2, 0.1;
  const Eigen::VectorXd s = L.step(prev, goal);
  CHECK(std::abs(s[1]) == doctest::Approx(0.05));  // joint b limits the move to a quarter
  CHECK(s[0] == doctest::Approx(0.1));
  CHECK(s[2] == doctest::Approx(0.025));
  CHECK(L.step(prev, goal, 0.01).cwiseAbs().maxCoeff() == doctest::Approx(0.01));
  CHECK_THROWS_AS(L.set_step_bounds(Eigen::VectorXd::Zero(3)), clam::ConfigError);
  CHECK_THROWS_AS(L.set_step_bounds(Eigen::VectorXd::Ones(2)), clam::ConfigError);
}

TEST_CASE("WorkspaceLimits") {
  WorkspaceLimits w;
  CHECK(w.contains({0.458325, 0.0, 0.36065}));  // home
  CHECK_FALSE(w.contains({0.3, 0.0, 0.0}));     // below the floor margin
  CHECK_FALSE(w.contains({0.05, 0.0, 0.3}));    // inside the minimum radius
  CHECK_FALSE(w.contains({std::nan(""), 0.0, 0.3}));
  const Eigen::Vector3d c = w.clamp({0.0, 0.0, -1.0});
  CHECK(w.contains(c, 1e-12));
  CHECK(w.violation({0.3, 0.0, 0.0}) == doctest::Approx(0.03));
  CHECK(w.violation({0.3, 0.0, 0.3}) == 0.0);
  CHECK(w.describe({0.3, 0.0, 0.0}).find("outside the workspace") != std::string::npos);
}

TEST_CASE("Watchdog") {
  Watchdog wd(50ms);
  const auto t0 = Watchdog::clock::now();
  CHECK_FALSE(wd.expired(t0 + 10s));  // disarmed until the first kick
  wd.kick(t0);
  CHECK_FALSE(wd.expired(t0 + 40ms));
  CHECK(wd.expired(t0 + 60ms));
  wd.kick(t0 + 60ms);
  CHECK_FALSE(wd.expired(t0 + 100ms));
  wd.disarm();
  CHECK_FALSE(wd.expired(t0 + 10s));
}

TEST_CASE("RateLoop: holds the rate and reports overruns without bursting") {
  RateLoop loop(50.0);
  CHECK(loop.period() == std::chrono::milliseconds(20));
  int callbacks = 0;
  loop.on_overrun([&](auto late, std::uint64_t) {
    ++callbacks;
    CHECK(late > 0ms);
  });
  const auto t0 = std::chrono::steady_clock::now();
  for (int i = 0; i < 10; ++i) CHECK(loop.wait());
  const auto dt = std::chrono::steady_clock::now() - t0;
  CHECK(dt >= 180ms);
  CHECK(dt < 400ms);
  CHECK(loop.stats().overruns == 0);

  std::this_thread::sleep_for(70ms);  // a tick whose work took 3.5 periods
  CHECK_FALSE(loop.wait());
  CHECK(loop.stats().overruns == 1);
  CHECK(callbacks == 1);
  CHECK(loop.stats().worst_overrun >= 40ms);
  // The schedule restarted from now: the next tick is a full period away, not an immediate burst.
  const auto t1 = std::chrono::steady_clock::now();
  CHECK(loop.wait());
  CHECK(std::chrono::steady_clock::now() - t1 >= 15ms);
  CHECK_THROWS_AS(RateLoop(0.0), clam::ConfigError);
  CHECK(RateLoop().rate_hz() == doctest::Approx(5.0));
}

TEST_CASE("ShutdownSignalGuard records SIGINT/SIGTERM and restores the previous handlers") {
  ShutdownSignalGuard::clear();
  struct sigaction before {};
  ::sigaction(SIGINT, nullptr, &before);
  {
    ShutdownSignalGuard guard;
    CHECK_FALSE(ShutdownSignalGuard::requested());
    std::raise(SIGINT);
    CHECK(ShutdownSignalGuard::requested());
    CHECK(ShutdownSignalGuard::signal() == SIGINT);
  }
  ShutdownSignalGuard::clear();
  {
    ShutdownSignalGuard guard;
    std::raise(SIGTERM);
    CHECK(ShutdownSignalGuard::signal() == SIGTERM);
  }
  ShutdownSignalGuard::clear();
  struct sigaction after {};
  ::sigaction(SIGINT, nullptr, &after);
  CHECK(reinterpret_cast<void*>(after.sa_handler) == reinterpret_cast<void*>(before.sa_handler));  // whatever was there is back
}
