// clam-widowx-controller's command line, parsed with CLI11 as strictly as ever: an unknown option,
// a value that is not a number or out of its range, an option given twice, or one that does not
// apply to the chosen backend is a usage error naming the option (exit status 2).
#pragma once

#include <clam/robot/arm/command_filter.hpp>
#include <clam/robot/arm/wx250s_model.hpp>
#include <clam/robot/safety.hpp>

#include <CLI/CLI.hpp>

#include <Eigen/Dense>

#include <cmath>
#include <cstdlib>
#include <iostream>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

namespace clam::widowx {

/// A bad command line: printed with "(see --help)", exit status 2.
struct UsageError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

/// A fault for the simulated servo bus (--sim-fault), applied once `at_s` seconds into the run.
struct SimFault {
  std::string kind;
  double arg = 0;
  double at_s = 0;
  bool done = false;
};

struct ControllerOptions {
  std::string policy, backend = "sim", device = "/dev/ttyUSB0", log_goals;
  int baud = 1'000'000;
  double rate = 5.0, seconds = 0;
  long long steps = 0, print_every = 0;  // print_every 0: once per second
  bool dry_run = false, quiet = false;
  robot::Joints6 home = robot::Joints6::Zero();
  std::optional<robot::Joints6> park;
  std::optional<Eigen::Vector3d> target;
  double gripper_closed = -0.35, gripper_open = 1.25;
  int bus_timeout_ms = 0;  // 0: the backend's default (20 ms on serial, 40 on the pty)
  int bus_retries = 3;
  long long max_bus_errors = 3;
  std::vector<SimFault> sim_faults;
};

namespace detail {

inline double parse_number(const std::string& text, const std::string& what) {
  char* end = nullptr;
  const double x = std::strtod(text.c_str(), &end);
  if (text.empty() || *end || !std::isfinite(x)) throw UsageError(what + ": '" + text + "' is not a number");
  return x;
}

/// "a,b,c" -> exactly n finite numbers.
inline std::vector<double> parse_reals(const std::string& v, const std::string& option, std::size_t n) {
  std::vector<double> out;
  std::size_t p = 0;
  for (;;) {
    const auto q = v.find(',', p);
    out.push_back(parse_number(v.substr(p, q == std::string::npos ? std::string::npos : q - p), option));
    if (q == std::string::npos) break;
    p = q + 1;
  }
  if (out.size() != n)
    throw UsageError(option + ": expected " + std::to_string(n) + " comma-separated values, got " + std::to_string(out.size()));
  return out;
}

/// Six joint angles inside the model's limits less the driver's margin.
inline robot::Joints6 parse_joints(const std::string& v, const std::string& option) {
  const auto x = parse_reals(v, option, 6);
  robot::Joints6 q;
  for (int i = 0; i < 6; ++i) q[i] = x[static_cast<std::size_t>(i)];
  const robot::JointLimiter lim = robot::wx250s_limiter(robot::SafetyConfig{});
  for (Eigen::Index j = 0; j < 6; ++j)
    if (!(q[j] >= lim.lower()[j] && q[j] <= lim.upper()[j]))
      throw UsageError(option + ": " + std::string(robot::wx250s_arm_joints[static_cast<std::size_t>(j)].name) + " = " + std::to_string(q[j]) +
                       " rad is outside its limits [" + std::to_string(lim.lower()[j]) + ", " + std::to_string(lim.upper()[j]) +
                       "] (the joint limits less the driver's 0.02 rad margin)");
  return q;
}

}  // namespace detail

/// "KIND[:ARG][@SECONDS],...": limp:ID, silent:ID, torque-off:ID, corrupt:P, stall:MS, disconnect.
inline std::vector<SimFault> parse_sim_faults(const std::string& list) {
  std::vector<SimFault> out;
  std::size_t p = 0;
  while (p < list.size()) {
    const auto q = list.find(',', p);
    const std::string item = list.substr(p, q == std::string::npos ? std::string::npos : q - p);
    p = q == std::string::npos ? list.size() : q + 1;
    const std::string where = "--sim-fault '" + item + "'";
    auto non_negative = [&](const std::string& text, const char* what) {
      const double x = detail::parse_number(text, where + ": " + what);
      if (x < 0) throw UsageError(where + ": " + what + " '" + text + "' is negative");
      return x;
    };
    SimFault f;
    std::string spec = item;
    if (const auto at = spec.find('@'); at != std::string::npos) {
      f.at_s = non_negative(spec.substr(at + 1), "time");
      spec = spec.substr(0, at);
    }
    const auto colon = spec.find(':');
    f.kind = spec.substr(0, colon);
    const bool needs_id = f.kind == "limp" || f.kind == "silent" || f.kind == "torque-off";
    const bool needs_arg = needs_id || f.kind == "corrupt" || f.kind == "stall";
    if (!needs_arg && f.kind != "disconnect")
      throw UsageError(where + ": unknown kind '" + f.kind + "' (limp, silent, torque-off, corrupt, stall, disconnect)");
    if (needs_arg != (colon != std::string::npos)) throw UsageError(where + ": " + f.kind + (needs_arg ? " needs" : " takes no") + " :ARG");
    if (needs_arg) f.arg = non_negative(spec.substr(colon + 1), "argument");
    if (needs_id && (f.arg != std::floor(f.arg) || f.arg < 1 || f.arg > 9)) throw UsageError(where + ": servo ID must be 1..9");
    if (f.kind == "corrupt" && f.arg > 1) throw UsageError(where + ": probability must be in [0, 1]");
    out.push_back(f);
  }
  return out;
}

/// The options, or nothing after --help (printed to stdout). UsageError for a bad command line.
inline std::optional<ControllerOptions> parse_controller_options(int argc, char** argv, const robot::Joints6& default_home) {
  ControllerOptions o;
  o.home = default_home;
  CLI::App app(
      "Runs a saved CLAM run-time policy (clam-train's or clam-widowx-demo-policy's policy.ckpt) on a WidowX 250 6-DOF: every tick it "
      "reads the observation [q(6), qd(6), gripper, ee xyz, ee rpy] (19 values), calls the policy and sends the 7-D action [dx dy dz "
      "droll dpitch dyaw gripper] through the driver, which enforces the safety limits (docs/widowx.md). Stops after --steps or "
      "--seconds, or on Ctrl-C / SIGTERM; torque is turned off on every exit.",
      "clam-widowx-controller");
  std::string home, park, target, sim_fault;
  app.add_option("--policy", o.policy, "run-time policy checkpoint")->required();
  app.add_option("--backend", o.backend, "sim (a simulated servo bus on a pty, real serial and driver code), mujoco (the MuJoCo arm), serial (a real arm)")
      ->check(CLI::Validator(
          [](std::string& v) { return v == "sim" || v == "mujoco" || v == "serial" ? std::string() : "'" + v + "' is not one of sim, mujoco, serial"; },
          "sim|mujoco|serial"))
      ->capture_default_str();
  auto* device = app.add_option("--device", o.device, "serial device of the U2D2 (serial backend)")->capture_default_str();
  auto* baud = app.add_option("--baud", o.baud, "bus baud rate (serial backend)")->check(CLI::Range(9600, 4'500'000))->capture_default_str();
  auto* rate = app.add_option("--rate", o.rate, "control rate, Hz (at most 50 on serial)")->check(CLI::Range(0.1, 200.0))->capture_default_str();
  app.add_option("--steps", o.steps, "stop after N ticks")->check(CLI::Range(1LL, 1'000'000'000LL));
  app.add_option("--seconds", o.seconds, "stop after S seconds of control")->check(CLI::Range(1e-3, 1e7));
  app.add_flag("--dry-run", o.dry_run, "print the action and the clamped joint goals each tick; no torque enable, no goal written, nothing moves");
  app.add_option("--home", home, "q1,...,q6: home pose reset() moves to (rad; default 0,-0.4,0.4,0,0.8,0)");
  app.add_option("--park", park, "q1,...,q6: joint pose to move to before torque off on a normal exit (rad)");
  app.add_option("--target", target, "x,y,z: report the final end-effector distance to this point (m)");
  auto* closed = app.add_option("--gripper-closed", o.gripper_closed, "gripper servo angle at closed fingers, rad (serial/sim)")
                     ->check(CLI::Range(-robot::pi, robot::pi))->capture_default_str();
  auto* open = app.add_option("--gripper-open", o.gripper_open, "gripper servo angle at open fingers, rad (serial/sim)")
                   ->check(CLI::Range(-robot::pi, robot::pi))->capture_default_str();
  auto* timeout = app.add_option("--bus-timeout-ms", o.bus_timeout_ms, "serial/sim: wait for each status packet (default 20 on serial, 40 on sim)")
                      ->check(CLI::Range(1, 1000));
  auto* retries = app.add_option("--bus-retries", o.bus_retries, "serial/sim: extra attempts of a failed bus transaction")
                      ->check(CLI::Range(0, 20))->capture_default_str();
  auto* budget = app.add_option("--max-bus-errors", o.max_bus_errors,
                                "serial/sim: ticks in a row that may fail with a bus error (bad or missing replies after all retries) before the run "
                                "stops; such a tick sends nothing (0 = stop at the first; docs/widowx.md, \"Bus errors\")")
                     ->check(CLI::Range(0LL, 1000LL))->capture_default_str();
  app.add_option("--print-every", o.print_every, "progress line every N ticks (default: once per second)")->check(CLI::Range(1LL, 1'000'000'000LL));
  app.add_option("--log-goals", o.log_goals, "write every joint goal sent (CSV; on sim: as received by the servos)");
  auto* faults = app.add_option("--sim-fault", sim_fault,
                                "sim backend: faults injected into the simulated servos during the run, KIND[:ARG][@SECONDS],... (seconds after the "
                                "first tick): limp:ID (goes limp and is pushed), silent:ID, torque-off:ID, corrupt:P (each reply corrupted with "
                                "probability P), stall:MS (the line dead for MS ms), disconnect");
  app.add_flag("--quiet", o.quiet, "only errors and the final summary");
  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp&) {
    std::cout << app.help();
    return std::nullopt;
  } catch (const CLI::ParseError& e) {
    throw UsageError(e.what());
  }
  // What does not apply to the chosen backend is an error, not silently ignored.
  const bool bus = o.backend != "mujoco";
  if (o.backend != "serial" && (device->count() || baud->count())) throw UsageError("--device / --baud apply to --backend serial only");
  if (o.backend != "sim" && faults->count()) throw UsageError("--sim-fault applies to --backend sim only");
  if (!bus && (timeout->count() || retries->count() || budget->count() || closed->count() || open->count()))
    throw UsageError("--bus-timeout-ms / --bus-retries / --max-bus-errors / --gripper-closed / --gripper-open apply to the sim and serial backends");
  if (o.backend == "serial" && rate->count() && o.rate > 50.0)
    throw UsageError("--rate: " + std::to_string(o.rate) + " Hz is above 50 Hz, the most the serial backend allows");
  if (!home.empty()) o.home = detail::parse_joints(home, "--home");
  if (!park.empty()) o.park = detail::parse_joints(park, "--park");
  if (!target.empty()) {
    const auto t = detail::parse_reals(target, "--target", 3);
    o.target = Eigen::Vector3d(t[0], t[1], t[2]);
  }
  o.sim_faults = parse_sim_faults(sim_fault);
  return o;
}

}  // namespace clam::widowx
