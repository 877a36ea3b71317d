// clam-widowx-controller end to end, as a user runs it: exit codes, messages, and the goal logs
// (on the sim backend: what the simulated servos received) checked against the joint limits.
#include <clam/control/runtime_policy.hpp>
#include <clam/models/mlp_variant.hpp>
#include <clam/robot/protocol/control_table.hpp>
#include <clam/robot/safety.hpp>
#include <clam/robot/arm/wx250s_model.hpp>

#include <doctest/doctest.h>

#include <chrono>
#include <csignal>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <fcntl.h>
#include <sys/wait.h>
#include <unistd.h>

using namespace std::chrono_literals;
namespace fs = std::filesystem;

namespace {

const std::string kDir = WX_TEST_DIR;

struct Proc {
  pid_t pid = -1;
  std::string out_path;
};

// Start the controller with stdout + stderr into a file.
Proc spawn(const std::vector<std::string>& args, const std::string& name) {
  fs::create_directories(kDir);
  Proc p;
  p.out_path = kDir + "/" + name + ".out";
  fs::remove(p.out_path);  // never read a previous run's output
  std::vector<std::string> full = {WX_CONTROLLER};
  full.insert(full.end(), args.begin(), args.end());
  p.pid = ::fork();
  REQUIRE(p.pid >= 0);
  if (p.pid == 0) {
    const int fd = ::open(p.out_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    if (fd < 0) ::_exit(126);
    ::dup2(fd, 1);
    ::dup2(fd, 2);
    std::vector<char*> argv;
    for (auto& s : full) argv.push_back(s.data());
    argv.push_back(nullptr);
    ::execv(argv[0], argv.data());
    ::_exit(127);
  }
  return p;
}

std::string slurp(const std::string& path) {
  std::ifstream f(path);
  std::stringstream s;
  s << f.rdbuf();
  return s.str();
}

int wait_exit(const Proc& p, std::chrono::seconds limit = 40s) {
  const auto end = std::chrono::steady_clock::now() + limit;
  int st = 0;
  for (;;) {
    const pid_t r = ::waitpid(p.pid, &st, WNOHANG);
    if (r == p.pid) break;
    if (std::chrono::steady_clock::now() > end) {
      ::kill(p.pid, SIGKILL);
      ::waitpid(p.pid, &st, 0);
      FAIL("controller did not exit within the time limit; output:\n" << slurp(p.out_path));
    }
    std::this_thread::sleep_for(20ms);
  }
  return WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
}

struct Run {
  int rc;
  std::string out;
};
Run run(const std::vector<std::string>& args, const std::string& name) {
  const Proc p = spawn(args, name);
  const int rc = wait_exit(p);
  return {rc, slurp(p.out_path)};
}

bool has(const std::string& s, const std::string& part) { return s.find(part) != std::string::npos; }

// A randomly initialised (untrained) run-time policy of the given sizes: only for the size check
// and, where MuJoCo is not built, for the plumbing.
std::string make_policy(clam::Index obs_dim, const std::string& name) {
  using Net = clam::MlpNet<float>;
  using P = clam::RuntimePolicy<Net, Net>;
  P::Spec spec{obs_dim, 7, 4, 1, false, true};
  clam::Network<Net> pol(clam::mlp_config<float>(obs_dim, {16}, 4, 0.2), 1);
  clam::Network<Net> dec(clam::mlp_config<float>(4, {16}, 7, 0.2), 2);
  P p(spec, clam::Normalizer<float>(obs_dim), clam::Normalizer<float>(7), std::move(pol), std::move(dec));
  clam::Vec<float> lo(7), hi(7);
  lo << -0.01f, -0.01f, -0.01f, -0.05f, -0.05f, -0.05f, 0.0f;
  hi << 0.01f, 0.01f, 0.01f, 0.05f, 0.05f, 0.05f, 1.0f;
  p.set_action_bounds(lo, hi);
  fs::create_directories(kDir);
  const std::string path = kDir + "/" + name + ".ckpt";
  p.save(path);
  return path;
}

std::string policy() {
#ifdef WX_DEMO_POLICY
  REQUIRE_MESSAGE(fs::exists(WX_DEMO_POLICY), "run the widowx_demo_policy test first (ctest -L widowx)");
  return WX_DEMO_POLICY;
#else
  return make_policy(19, "plumbing-policy");
#endif
}

struct Row {
  double t;
  std::string source;
  int servo, addressed;
  std::string reg;
  double value;
  bool accepted;
};

std::vector<Row> read_log(const std::string& path) {
  std::ifstream f(path);
  REQUIRE_MESSAGE(f.good(), "no goal log at " << path);
  std::string line;
  std::getline(f, line);
  CHECK(line == "time_s,source,servo_id,addressed_id,register,value,accepted");
  std::vector<Row> rows;
  while (std::getline(f, line)) {
    std::stringstream s(line);
    std::string c[7];
    for (auto& x : c) std::getline(s, x, ',');
    rows.push_back({std::stod(c[0]), c[1], std::stoi(c[2]), std::stoi(c[3]), c[4], std::stod(c[5]), c[6] == "1"});
  }
  return rows;
}

// Position goals inside the joint limits with the driver's margin (in ticks, +-1 for rounding),
// steps within max_joint_step, shadows reached only through their primary, PWM within its limit.
std::size_t check_limits(const std::vector<Row>& rows) {
  using namespace clam::robot;
  const SafetyConfig S;
  const double step_ticks = S.max_joint_step * ticks_per_rad + 1.0;
  std::map<int, double> last;
  std::size_t positions = 0;
  for (const Row& r : rows) {
    CAPTURE(r.servo);
    CAPTURE(r.value);
    if (r.servo == 3 || r.servo == 5) CHECK(r.addressed == r.servo - 1);
    if (r.reg == "goal_pwm") {
      CHECK(r.servo == wx250s_gripper_joint.id);
      CHECK(std::abs(r.value) <= 300);
      continue;
    }
    if (r.reg == "gripper_opening") {
      CHECK(r.value >= 0.0);
      CHECK(r.value <= 1.0);
      continue;
    }
    REQUIRE(r.reg == "goal_position");
    int j = -1;
    for (std::size_t k = 0; k < 6; ++k)
      if (wx250s_arm_joints[k].id == r.servo || wx250s_arm_joints[k].shadow_id == r.servo) j = static_cast<int>(k);
    REQUIRE(j >= 0);
    const auto& js = wx250s_arm_joints[static_cast<std::size_t>(j)];
    CHECK(r.value >= rad_to_ticks(js.lower + S.joint_margin) - 1);
    CHECK(r.value <= rad_to_ticks(js.upper - S.joint_margin) + 1);
    if (last.count(r.servo)) CHECK(std::abs(r.value - last[r.servo]) <= step_ticks);
    last[r.servo] = r.value;
    ++positions;
  }
  return positions;
}

}  // namespace

TEST_CASE("sim: the policy drives the real driver on the simulated bus; limits kept, torque off at exit") {
  const std::string log = kDir + "/sim-goals.csv";
  const Run r = run({"--policy", policy(), "--backend", "sim", "--rate", "20", "--steps", "15", "--log-goals", log}, "sim");
  INFO(r.out);
  CHECK(r.rc == 0);
  CHECK(has(r.out, "done: 15 ticks"));
  CHECK(has(r.out, "torque off on all 9 servos (read back from the simulated servos)"));
  const auto rows = read_log(log);
  for (const Row& row : rows) CHECK(row.source == "simulator");
  CHECK(check_limits(rows) > 15 * 6);  // the reset move plus one goal per tick on every joint
}

#ifdef WX_HAVE_MUJOCO
TEST_CASE("mujoco: the policy drives the MuJoCo arm through RobotInterface; limits kept") {
  const std::string log = kDir + "/mujoco-goals.csv";
  const Run r = run({"--policy", policy(), "--backend", "mujoco", "--rate", "50", "--steps", "25", "--target", "0.32,0.12,0.14",
                     "--log-goals", log},
                    "mujoco");
  INFO(r.out);
  CHECK(r.rc == 0);
  CHECK(has(r.out, "done: 25 ticks"));
  CHECK(has(r.out, "final distance"));
  CHECK(has(r.out, "actuators off"));
  const auto rows = read_log(log);
  CHECK(check_limits(rows) >= 25 * 6);
}

TEST_CASE("dry_run_mujoco: prints the commands, commands nothing") {
  const std::string log = kDir + "/dry-mujoco-goals.csv";
  const Run r = run({"--policy", policy(), "--backend", "mujoco", "--dry-run", "--rate", "50", "--steps", "5", "--log-goals", log},
                    "dry-mujoco");
  INFO(r.out);
  CHECK(r.rc == 0);
  CHECK(has(r.out, "tick 5: action ["));
  CHECK(has(r.out, "would send goal ["));
  CHECK(has(r.out, "mujoco: 0 joint goals commanded, simulated time 0.000000 s"));
  CHECK(read_log(log).empty());
}
#endif

TEST_CASE("dry_run_sim: prints the commands; no torque, no position goal reaches a servo") {
  const std::string log = kDir + "/dry-sim-goals.csv";
  const Run r = run({"--policy", policy(), "--backend", "sim", "--dry-run", "--rate", "20", "--steps", "6", "--log-goals", log}, "dry-sim");
  INFO(r.out);
  CHECK(r.rc == 0);
  CHECK(has(r.out, "tick 6: action ["));
  CHECK(has(r.out, "would send goal ["));
  CHECK(has(r.out, "simulator: 0 goal-position writes"));
  CHECK(has(r.out, "torque on during 0 ticks, largest servo travel 0.0000 rad"));
  // The only goals the servos saw: the driver's start-up "Goal PWM = 0" to the gripper (a stop).
  for (const Row& row : read_log(log)) {
    CHECK(row.reg == "goal_pwm");
    CHECK(row.value == 0);
  }
}

TEST_CASE("mismatch: a policy of the wrong observation size is refused, naming both sizes") {
  const std::string bad = make_policy(12, "policy-obs12");
  const Run r = run({"--policy", bad, "--backend", "sim", "--steps", "3"}, "mismatch");
  INFO(r.out);
  CHECK(r.rc == 1);
  CHECK(has(r.out, "expects 12 observation values"));
  CHECK(has(r.out, "the WidowX observation has 19 values"));
  CHECK_FALSE(has(r.out, "backend sim"));  // refused before any robot was opened
  const Run u = run({"--policy", bad, "--backend", "warp"}, "usage");
  CHECK(u.rc == 2);
  CHECK(has(u.out, "--backend: 'warp' is not one of sim, mujoco, serial"));
}

TEST_CASE("signal: SIGTERM mid-run stops the loop and leaves every servo with torque off") {
  const Proc p = spawn({"--policy", policy(), "--backend", "sim", "--rate", "20", "--print-every", "1"}, "signal");
  // Wait for the control loop to run, then stop it like a service manager would.
  const auto end = std::chrono::steady_clock::now() + 20s;
  while (!has(slurp(p.out_path), "tick 3 ") && std::chrono::steady_clock::now() < end) std::this_thread::sleep_for(20ms);
  REQUIRE_MESSAGE(has(slurp(p.out_path), "tick 3 "), slurp(p.out_path));
  ::kill(p.pid, SIGTERM);
  const int rc = wait_exit(p);
  const std::string out = slurp(p.out_path);
  INFO(out);
  CHECK(rc == 0);
  CHECK(has(out, "stopped by SIGTERM"));
  CHECK(has(out, "torque off on all 9 servos (read back from the simulated servos)"));
}

// ---- faults injected into the simulated servos mid-run (--sim-fault) ------------------------------

TEST_CASE("faults: a joint going limp mid-run ends the run with exit 1 naming the joint; torque off on all nine") {
  const Run r = run({"--policy", policy(), "--backend", "sim", "--rate", "20", "--seconds", "6", "--sim-fault", "limp:7@0.3"}, "fault-limp");
  INFO(r.out);
  CHECK(r.rc == 1);
  CHECK(has(r.out, "sim fault: limp 7"));
  CHECK(has(r.out, "wrist_angle"));
  CHECK(has(r.out, "not following"));
  CHECK(has(r.out, "torque off on all 9 servos (read back from the simulated servos)"));
}

// The bus-error budget: a 100 ms stall at the serial backend's time-outs (20 ms, 3 retries) is ridden out;
// a 400 ms stall, longer than any one transaction's retries, makes ticks fail: skipped within the budget,
// the end of the run without one.
TEST_CASE("faults: stalls of the line are ridden out by the bus-error budget, and end the run without one") {
  const std::vector<std::string> common = {"--policy", policy(), "--backend", "sim", "--rate", "50", "--steps", "40", "--bus-timeout-ms", "20"};
  auto with = [&](std::vector<std::string> extra) {
    std::vector<std::string> args = common;
    args.insert(args.end(), extra.begin(), extra.end());
    return args;
  };
  const Run short_stall = run(with({"--sim-fault", "stall:100@0.2"}), "fault-stall-100");
  INFO(short_stall.out);
  CHECK(short_stall.rc == 0);
  const Run skipped = run(with({"--bus-retries", "2", "--max-bus-errors", "20", "--sim-fault", "stall:400@0.2"}), "fault-stall-400");
  INFO(skipped.out);
  CHECK(skipped.rc == 0);
  CHECK(has(skipped.out, "bus error on tick"));
  CHECK(has(skipped.out, "tick(s) skipped"));
  const Run stopped = run(with({"--bus-retries", "2", "--max-bus-errors", "0", "--sim-fault", "stall:400@0.2"}), "fault-stall-400-nobudget");
  INFO(stopped.out);
  CHECK(stopped.rc == 1);
  CHECK(has(stopped.out, "no status packet"));
}

TEST_CASE("faults: 1 % corrupted replies do not end a run") {
  const Run r = run({"--policy", policy(), "--backend", "sim", "--rate", "50", "--steps", "60", "--sim-fault", "corrupt:0.01"}, "fault-corrupt");
  INFO(r.out);
  CHECK(r.rc == 0);
  CHECK(has(r.out, "done: 60 ticks"));
}

TEST_CASE("faults: a silent gripper ends the run naming it; torque off is still sent to every servo first") {
  const Run r = run({"--policy", policy(), "--backend", "sim", "--rate", "20", "--seconds", "6", "--sim-fault", "silent:9@0.3"}, "fault-silent");
  INFO(r.out);
  CHECK(r.rc == 1);
  CHECK(has(r.out, "servo ID 9 (gripper)"));
  CHECK(has(r.out, "torque off was sent"));
  CHECK(has(r.out, "torque still on at 1 simulated servos"));  // the unplugged gripper itself
}

TEST_CASE("faults: a vanished bus says torque off could not be sent, never that it could not be verified") {
  const Run r = run({"--policy", policy(), "--backend", "sim", "--rate", "20", "--seconds", "6", "--sim-fault", "disconnect@0.3"}, "fault-gone");
  INFO(r.out);
  CHECK(r.rc == 1);
  CHECK(has(r.out, "torque off could not be sent"));
  CHECK_FALSE(has(r.out, "could not be verified"));
}

TEST_CASE("faults: malformed --sim-fault lists are usage errors naming the item") {
  const Run a = run({"--policy", policy(), "--backend", "sim", "--sim-fault", "melt:3"}, "fault-usage-kind");
  CHECK(a.rc == 2);
  CHECK(has(a.out, "unknown kind 'melt'"));
  const Run b = run({"--policy", policy(), "--backend", "sim", "--sim-fault", "limp:12@1"}, "fault-usage-id");
  CHECK(b.rc == 2);
  CHECK(has(b.out, "servo ID must be 1..9"));
  const Run c = run({"--policy", policy(), "--backend", "mujoco", "--sim-fault", "stall:5"}, "fault-usage-backend");
  CHECK(c.rc == 2);
}
