// clam-widowx-controller: a saved CLAM run-time policy driving a WidowX 250 6-DOF.
//
// Each tick of a fixed-rate loop (RateLoop, default 5 Hz): read the robot's observation, call the
// policy's act() (latent policy + action decoder, or a direct policy), and send the decoded 7-D
// action through the robot's RobotInterface, whose driver applies every safety limit. Backends:
//   sim      the simulated servo bus on a pseudo-terminal, driven through the real SerialPort and
//            WidowX driver (everything but the servos is the production code path)
//   mujoco   the MuJoCo WidowX-like arm behind RobotInterface (clam_widowx/mujoco_widowx.hpp)
//   serial   a real arm on a U2D2 (--device, --baud)
// --dry-run prints what would be commanded (action, clamped joint goals) and moves nothing.
// See docs/widowx.md, "The controller".
#include <clam/control/runtime_policy.hpp>
#include <clam/io/checkpoint.hpp>
#include <clam/models/mlp_variant.hpp>
#include <clam/robot/arm/command_filter.hpp>
#include <clam/robot/arm/widowx.hpp>
#include <clam/robot/protocol/serial_port.hpp>
#include <clam/robot/rate_loop.hpp>
#include <clam/robot/robot_interface.hpp>
#include <clam/robot/safety.hpp>
#include <clam/robot/testing/sim_servo_bus.hpp>

#include "clam_widowx/demo_task.hpp"
#ifdef CLAM_WIDOWX_HAVE_MUJOCO
#include "clam_widowx/mujoco_widowx.hpp"
#endif
#include "controller_options.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <memory>
#include <optional>
#include <string>
#include <vector>

using namespace clam;
using namespace clam::robot;
using namespace clam::robot::testing;  // the sim backend: the simulated servo bus
using Clock = std::chrono::steady_clock;

namespace {

// ---- policy -----------------------------------------------------------------------------------

using Net = MlpNet<float>;

std::unique_ptr<ActionPolicy<float>> load_policy(const std::string& path) {
  const Checkpoint ck = Checkpoint::read(path);  // throws CheckpointError naming the file
  if (!ck.has_meta("kind") || ck.meta("kind") != RuntimePolicy<Net>::kKind)
    throw CheckpointError(path + ": not a clam run-time policy checkpoint (write one with clam-train or clam-widowx-demo-policy)");
  if (ck.meta("has_decoder") == "1") return std::make_unique<RuntimePolicy<Net, Net>>(RuntimePolicy<Net, Net>::load(path));
  return std::make_unique<RuntimePolicy<Net>>(RuntimePolicy<Net>::load(path));
}

// The policy must speak the robot's observation and action: refuse before touching any robot.
void check_policy_sizes(const ActionPolicy<float>& p, const std::string& path) {
  const Index obs = Observation::vector_size(6), act = wx250s_action_size;
  if (p.obs_dim() == obs && p.act_dim() == act) return;
  throw std::runtime_error("policy " + path + " expects " + std::to_string(p.obs_dim()) + " observation values and produces " +
                           std::to_string(p.act_dim()) + " action values, but the WidowX observation has " + std::to_string(obs) +
                           " values [q(6), qd(6), gripper, ee xyz, ee rpy] and its action " + std::to_string(act) +
                           " [dx dy dz droll dpitch dyaw gripper]; train the policy on data recorded through this driver's "
                           "observe()/apply_action() (docs/widowx.md)");
}

// ---- backends ---------------------------------------------------------------------------------

struct GoalRow {
  double time_s;
  std::string source;
  int servo_id, addressed_id;
  std::string reg;
  double value;
  bool accepted;
};

void write_rows(const std::string& path, const std::vector<GoalRow>& rows) {
  std::ofstream f(path);
  if (!f) throw std::runtime_error("--log-goals: cannot write '" + path + "'");
  f << "time_s,source,servo_id,addressed_id,register,value,accepted\n";
  char buf[256];
  for (const auto& r : rows) {
    std::snprintf(buf, sizeof buf, "%.6f,%s,%d,%d,%s,%.6g,%d\n", r.time_s, r.source.c_str(), r.servo_id, r.addressed_id, r.reg.c_str(),
                  r.value, r.accepted ? 1 : 0);
    f << buf;
  }
  if (!f) throw std::runtime_error("--log-goals: writing '" + path + "' failed");
}

// Joint goals as rows, servo IDs of the commanded servos, values in ticks (like the servo log).
void append_goal(std::vector<GoalRow>& rows, double t, const std::string& source, const Joints6& q) {
  for (std::size_t j = 0; j < 6; ++j) {
    const int id = wx250s_arm_joints[j].id;
    rows.push_back({t, source, id, id, "goal_position", static_cast<double>(rad_to_ticks(q[static_cast<Eigen::Index>(j)])), true});
  }
}

class Backend {
 public:
  virtual ~Backend() = default;
  virtual RobotInterface& robot() = 0;
  /// What apply_action(a) would command now (nothing sent).
  virtual ArmCommand preview(const Action& a) = 0;
  /// After a real apply_action(): the goal the driver sent (for the driver-side goal log).
  virtual void record_sent() {}
  virtual void park(const Joints6& q) = 0;
  /// Torque off (idempotent, best effort); returns a line for the log.
  virtual std::string torque_off() = 0;
  /// Called after every tick, `elapsed_s` after the first one started.
  virtual void after_tick(double /*elapsed_s*/) {}
  virtual std::string describe() const = 0;
  virtual std::vector<GoalRow> goal_rows() const = 0;
  virtual std::string summary() const { return ""; }
};

WidowXConfig driver_config(const widowx::ControllerOptions& opt, bool sim) {
  const double rate = opt.rate;
  WidowXConfig c;
  c.home = opt.home;
  c.control_rate_hz = rate;
  // A goal every period: the time-based profile spans about two periods (400/100 ms at 5 Hz, the
  // driver default), or the arm would only cover a fraction of each step.
  const auto prof = std::chrono::milliseconds(std::clamp<long long>(std::llround(2000.0 / rate), 50, 2000));
  c.control_profile = {prof, prof / 4};
  // The watchdog must not trip between two ticks at low rates.
  c.safety.watchdog_timeout = std::max<std::chrono::milliseconds>(std::chrono::milliseconds(1000),
                                                                  std::chrono::milliseconds(std::llround(3000.0 / rate)));
  c.gripper.closed_rad = opt.gripper_closed;
  c.gripper.open_rad = opt.gripper_open;
  // A pty on a shared machine gets a generous time-out, as in the driver's tests.
  c.bus.timeout = std::chrono::milliseconds(opt.bus_timeout_ms > 0 ? opt.bus_timeout_ms : sim ? 40 : 20);
  c.bus.retries = opt.bus_retries;
  if (sim) c.bus.quiet_time = std::chrono::milliseconds(3);
  return c;
}

/// The real driver, on a real serial port or on the simulated servo bus.
class DriverBackend final : public Backend {
 public:
  DriverBackend(std::unique_ptr<SimServoBus> sim, std::unique_ptr<Transport> port, WidowXConfig cfg, std::vector<widowx::SimFault> faults = {})
      : sim_(std::move(sim)), arm_(std::make_unique<WidowX>(std::move(port), std::move(cfg))), faults_(std::move(faults)) {}

  RobotInterface& robot() override { return *arm_; }
  ArmCommand preview(const Action& a) override { return arm_->preview_action(a); }
  void record_sent() override {
    if (!sim_) append_goal(rows_, std::chrono::duration<double>(Clock::now() - t0_).count(), "driver", arm_->last_goal());
  }
  void park(const Joints6& q) override { arm_->move_to_joints(q); }
  std::string torque_off() override {
    std::string line;
    try {
      arm_->disable_torque();  // broadcast first, then verified: every servo reads Torque Enable = 0
      line = "torque off on all 9 servos (Torque Enable read back)";
    } catch (const TorqueOffError& e) {
      line = e.what();  // sent but not verified on some servos, or not sent at all (the port failed)
    } catch (const std::exception& e) {
      line = std::string("torque off failed: ") + e.what();
    }
    if (!sim_) return line;
    int on = 0;
    for (std::uint8_t id : wx250s_all_ids) on += sim_->state(id).torque ? 1 : 0;
    const std::string readback = on == 0 ? "torque off on all 9 servos (read back from the simulated servos)"
                                         : "torque still on at " + std::to_string(on) + " simulated servos";
    return line.rfind("torque off on all 9", 0) == 0 ? readback : line + "\n" + readback;
  }
  void after_tick(double elapsed_s) override {
    if (!sim_) return;
    for (widowx::SimFault& f : faults_)
      if (!f.done && elapsed_s >= f.at_s) inject(f);
    if (disconnected_) return;
    for (std::uint8_t id : wx250s_all_ids)
      if (sim_->state(id).torque) {
        ++torque_on_ticks_;
        break;
      }
  }
  std::string describe() const override {
    std::string d = sim_ ? "simulated servo bus on " + sim_->device_path() + " (real SerialPort and WidowX driver)" : "WidowX on the serial bus";
    for (const std::string& n : arm_->limits().narrowed) d += "\n  servo limit narrower than the model: " + n;
    return d;
  }
  void inject(widowx::SimFault& f) {
    f.done = true;
    const auto id = static_cast<std::uint8_t>(f.arg);
    std::printf("sim fault: %s", f.kind.c_str());
    if (f.kind == "limp") {
      for (const auto& j : wx250s_arm_joints)
        if (j.id == id || j.shadow_id == id) {
          for (int s : {static_cast<int>(j.id), j.shadow_id})
            if (s > 0) {
              sim_->set_limp(static_cast<std::uint8_t>(s), true);
              sim_->push(static_cast<std::uint8_t>(s), 1.0);
            }
        }
      if (id == wx250s_gripper_joint.id) sim_->set_limp(id, true);
    } else if (f.kind == "silent") {
      sim_->set_unresponsive(id, true);
    } else if (f.kind == "torque-off") {
      sim_->force_torque_off(id);
    } else if (f.kind == "corrupt") {
      RandomFaults rf;
      rf.corrupt = f.arg;
      rf.seed = 7;
      sim_->set_random_faults(rf);
    } else if (f.kind == "stall") {
      sim_->stall(std::chrono::milliseconds(std::llround(f.arg)));
    } else if (f.kind == "disconnect") {
      sim_->disconnect();
      disconnected_ = true;
    }
    if (f.kind != "disconnect") std::printf(" %g", f.arg);
    std::printf("\n");
    std::fflush(stdout);
  }
  std::vector<GoalRow> goal_rows() const override {
    if (!sim_) return rows_;
    std::vector<GoalRow> rows;
    const auto log = sim_->goal_log();
    const auto t0 = log.empty() ? Clock::now() : log.front().time;
    for (const GoalRecord& g : log) {
      const char* reg = g.address == reg::goal_position.address ? "goal_position"
                        : g.address == reg::goal_pwm.address    ? "goal_pwm"
                        : g.address == reg::goal_velocity.address ? "goal_velocity"
                                                                  : "goal_current";
      rows.push_back({std::chrono::duration<double>(g.time - t0).count(), "simulator", g.servo_id, g.addressed_id, reg,
                      static_cast<double>(g.value), g.accepted});
    }
    return rows;
  }
  std::string summary() const override {
    const BusStats b = arm_->bus_stats();
    char bus[200];
    std::snprintf(bus, sizeof bus, "bus: %llu transactions, %llu retries, %llu time-outs, %llu CRC errors",
                  static_cast<unsigned long long>(b.transactions), static_cast<unsigned long long>(b.retries),
                  static_cast<unsigned long long>(b.timeouts), static_cast<unsigned long long>(b.crc_errors));
    if (!sim_) return bus;
    std::size_t positions = 0, pwm = 0, pwm_nonzero = 0;
    for (const GoalRecord& g : sim_->goal_log()) {
      if (g.address == reg::goal_position.address) ++positions;
      if (g.address == reg::goal_pwm.address) {
        ++pwm;
        pwm_nonzero += g.value != 0;
      }
    }
    double travel = 0;
    for (std::uint8_t id : wx250s_all_ids) {
      const SimServoState s = sim_->state(id);
      travel = std::max(travel, (s.max_position_seen - s.min_position_seen) / ticks_per_rad);
    }
    char buf[400];
    std::snprintf(buf, sizeof buf,
                  "simulator: %zu goal-position writes, %zu goal-PWM writes (%zu non-zero), torque on during %lld ticks, "
                  "largest servo travel %.4f rad",
                  positions, pwm, pwm_nonzero, torque_on_ticks_, travel);
    return std::string(bus) + "\n" + buf;
  }

 private:
  std::unique_ptr<SimServoBus> sim_;  // declared first: destroyed after the driver (which turns torque off)
  std::unique_ptr<WidowX> arm_;
  std::vector<GoalRow> rows_;
  Clock::time_point t0_ = Clock::now();
  long long torque_on_ticks_ = 0;
  std::vector<widowx::SimFault> faults_;
  bool disconnected_ = false;
};

#ifdef CLAM_WIDOWX_HAVE_MUJOCO
class MujocoBackend final : public Backend {
 public:
  explicit MujocoBackend(widowx::MujocoWidowXConfig cfg) : arm_(std::move(cfg)) {}
  RobotInterface& robot() override { return arm_; }
  ArmCommand preview(const Action& a) override { return arm_.preview_action(a); }
  void park(const Joints6& q) override { arm_.move_to_joints(q); }
  std::string torque_off() override {
    arm_.disable_torque();
    return "actuators off (MuJoCo arm)";
  }
  std::string describe() const override { return "MuJoCo WidowX-like arm (clam_mujoco, lock-step physics)"; }
  std::vector<GoalRow> goal_rows() const override {
    std::vector<GoalRow> rows;
    for (const auto& g : arm_.goal_log()) {
      append_goal(rows, g.sim_time, "mujoco", g.q);
      rows.push_back({g.sim_time, "mujoco", wx250s_gripper_joint.id, wx250s_gripper_joint.id, "gripper_opening", g.gripper, true});
    }
    return rows;
  }
  std::string summary() const override {
    return "mujoco: " + std::to_string(arm_.goal_log().size()) + " joint goals commanded, simulated time " +
           std::to_string(arm_.sim_time()) + " s";
  }

 private:
  widowx::MujocoWidowX arm_;
};
#endif

// ---- helpers ----------------------------------------------------------------------------------

double ms(Clock::duration d) { return std::chrono::duration<double, std::milli>(d).count(); }

struct TickStats {
  long long n = 0;
  double work_sum = 0, work_max = 0, act_sum = 0, act_max = 0;
  void add(double work_ms, double act_ms) {
    ++n;
    work_sum += work_ms;
    work_max = std::max(work_max, work_ms);
    act_sum += act_ms;
    act_max = std::max(act_max, act_ms);
  }
};

std::string describe_action(const Action& a) {
  char buf[200];
  std::snprintf(buf, sizeof buf, "[%+.4f %+.4f %+.4f | %+.4f %+.4f %+.4f | %.3f]", a[0], a[1], a[2], a[3], a[4], a[5], a[6]);
  return buf;
}

int run(int argc, char** argv) {
  const auto parsed = widowx::parse_controller_options(argc, argv, widowx::demo::home_pose());
  if (!parsed) return 0;  // --help
  const widowx::ControllerOptions& opt = *parsed;
  const std::string& policy_path = opt.policy;
  const std::string& backend_name = opt.backend;
  const double rate = opt.rate;
  const long long max_steps = opt.steps, max_bus_errors = opt.max_bus_errors;
  const double max_seconds = opt.seconds;
  const bool dry = opt.dry_run, quiet = opt.quiet;
  const Joints6 home = opt.home;
  const std::optional<Joints6>& park = opt.park;
  const std::optional<Eigen::Vector3d>& target = opt.target;
  const long long print_every = opt.print_every > 0 ? opt.print_every : std::max<long long>(1, std::llround(rate));
  const std::string& log_path = opt.log_goals;

  // Signals only set a flag from here on; the driver's monitor thread turns torque off at once
  // even if this loop is stuck, and the loop stops at its next check.
  ShutdownSignalGuard signals;

  // 1. The policy, checked against the robot's sizes before any robot is touched.
  auto policy = load_policy(policy_path);
  check_policy_sizes(*policy, policy_path);
  std::printf("policy %s: %lld observation values -> %lld action values\n", policy_path.c_str(), static_cast<long long>(policy->obs_dim()),
              static_cast<long long>(policy->act_dim()));

  // 2. The robot.
  std::unique_ptr<Backend> backend;
  if (backend_name == "sim") {
    // The simulated arm starts a little away from home, so reset() really streams a move.
    std::array<double, 6> start{};
    const double offset[6] = {0.12, -0.10, 0.10, 0.0, -0.10, 0.0};
    for (int i = 0; i < 6; ++i) start[static_cast<std::size_t>(i)] = home[i] + offset[i];
    auto sim = std::make_unique<SimServoBus>(SimServoBus::wx250s_servos(start, 0.0));
    auto port = std::make_unique<SerialPort>(SerialPortOptions{sim->device_path(), 1'000'000});
    backend = std::make_unique<DriverBackend>(std::move(sim), std::move(port), driver_config(opt, true), opt.sim_faults);
  } else if (backend_name == "serial") {
    SerialPortOptions so;
    so.device = opt.device;
    so.baud = opt.baud;
    baud_to_speed(so.baud);  // an unsupported rate fails here, naming the value
    backend = std::make_unique<DriverBackend>(nullptr, std::make_unique<SerialPort>(so), driver_config(opt, false));
  } else {
#ifdef CLAM_WIDOWX_HAVE_MUJOCO
    widowx::MujocoWidowXConfig mc;
    mc.control_rate_hz = rate;
    mc.home = home;
    const double offset[6] = {0.12, -0.10, 0.10, 0.0, -0.10, 0.0};
    for (int i = 0; i < 6; ++i) mc.start[i] = home[i] + offset[i];
    backend = std::make_unique<MujocoBackend>(mc);
#else
    throw std::runtime_error("--backend mujoco: this build has no MuJoCo backend (configure with -DCLAM_BUILD_MUJOCO=ON and libmujoco-dev)");
#endif
  }
  RobotInterface& robot = backend->robot();
  std::printf("backend %s: %s, %s at %.3g Hz\n", backend_name.c_str(), backend->describe().c_str(), robot.name().c_str(), rate);

  bool stopped_by_signal = false;
  auto signal_name = [] { return ShutdownSignalGuard::signal() == SIGINT ? "SIGINT" : "SIGTERM"; };
  int status = 0;
  TickStats stats;
  RateLoop loop(rate);
  long long printed_overruns = 0;
  loop.on_overrun([&](Clock::duration late, std::uint64_t tick) {
    if (++printed_overruns <= 10)
      std::printf("overrun: tick %llu ended %.2f ms after its slot (period %.2f ms)%s\n", static_cast<unsigned long long>(tick), ms(late),
                  ms(loop.period()), printed_overruns == 10 ? "; further overruns are only counted" : "");
  });
  Observation obs;
  Clock::time_point t_start;
  long long bad_in_row = 0, skipped_ticks = 0;
  try {
    // 3. Home (not in a dry run: reset() turns torque on and moves).
    if (ShutdownSignalGuard::requested()) throw std::runtime_error("stopped before reset");
    if (dry) {
      std::printf("dry run: no torque enable, no goal written; each tick prints what would be sent\n");
      obs = robot.observe();
    } else {
      std::printf("reset: moving to home %s rad\n", format_values(home, "%.3f").c_str());
      obs = robot.reset();
    }
    std::printf("start: ee (%.4f, %.4f, %.4f) m, rpy (%.3f, %.3f, %.3f) rad, gripper %.2f\n", obs.ee_position.x(), obs.ee_position.y(),
                obs.ee_position.z(), obs.ee_rpy.x(), obs.ee_rpy.y(), obs.ee_rpy.z(), obs.gripper);
    std::fflush(stdout);

    // 4. The control loop.
    policy->reset();
    std::vector<float> o(static_cast<std::size_t>(policy->obs_dim())), a(static_cast<std::size_t>(policy->act_dim()));
    loop.restart();
    t_start = Clock::now();
    Action action(wx250s_action_size);
    for (long long tick = 1;; ++tick) {
      if (ShutdownSignalGuard::requested()) break;
      const auto t0 = Clock::now();
      double act_ms = 0;
      try {
        obs = robot.observe();
        const Eigen::VectorXd ov = obs.to_vector();
        for (std::size_t i = 0; i < o.size(); ++i) o[i] = static_cast<float>(ov[static_cast<Eigen::Index>(i)]);
        const auto ta = Clock::now();
        policy->act(o, a);
        act_ms = ms(Clock::now() - ta);
        for (Index i = 0; i < action.size(); ++i) action[i] = a[static_cast<std::size_t>(i)];
        if (dry) {
          const ArmCommand c = backend->preview(action);
          if (!quiet)
            std::printf("tick %lld: action %s -> would send goal %s rad, gripper %.3f; limits: %s\n", tick, describe_action(action).c_str(),
                        format_values(c.goal).c_str(), c.gripper, c.limits().c_str());
        } else {
          robot.apply_action(action);
          backend->record_sent();
        }
        bad_in_row = 0;
      } catch (const std::exception& e) {
        // Bad or missing replies after all of the bus's retries: ride out up to --max-bus-errors
        // such ticks in a row (nothing more is sent this tick; the arm keeps its last goal, at most
        // one step away). Anything else, or one more, ends the run.
        if (!is_transient_bus_error(e) || ShutdownSignalGuard::requested() || ++bad_in_row > max_bus_errors) throw;
        ++skipped_ticks;
        if (skipped_ticks <= 10)
          std::printf("bus error on tick %lld, skipped (%lld of %lld allowed in a row): %s\n", tick, bad_in_row, max_bus_errors, e.what());
        std::fflush(stdout);
        loop.wait();
        continue;
      }
      backend->after_tick(std::chrono::duration<double>(Clock::now() - t_start).count());
      stats.add(ms(Clock::now() - t0), act_ms);
      const double elapsed = std::chrono::duration<double>(Clock::now() - t_start).count();
      if (!quiet && !dry && tick % print_every == 0)
        std::printf("tick %lld t=%.2f s: ee (%.4f, %.4f, %.4f) m, gripper %.2f, action %s, work %.2f ms (act %.3f ms), overruns %llu\n",
                    tick, elapsed, obs.ee_position.x(), obs.ee_position.y(), obs.ee_position.z(), obs.gripper,
                    describe_action(action).c_str(), ms(Clock::now() - t0), act_ms,
                    static_cast<unsigned long long>(loop.stats().overruns));
      std::fflush(stdout);
      if (max_steps && tick >= max_steps) break;
      if (max_seconds > 0 && elapsed + 1.0 / rate > max_seconds + 1e-9) break;
      loop.wait();
    }
    stopped_by_signal = ShutdownSignalGuard::requested();
    try {
      obs = robot.observe();  // where the last action left the arm (for the summary)
    } catch (const std::exception& e) {
      if (!is_transient_bus_error(e)) throw;  // a bus error here only costs the summary its last reading
    }
    if (park && !dry && !stopped_by_signal) {
      std::printf("park: moving to %s rad\n", format_values(*park, "%.3f").c_str());
      backend->park(*park);
    }
  } catch (const std::exception& e) {
    if (ShutdownSignalGuard::requested()) {
      stopped_by_signal = true;  // the driver faulted on purpose: the monitor turned torque off
    } else {
      std::fprintf(stderr, "error: %s\n", e.what());
      status = 1;
    }
  }
  if (stopped_by_signal) std::printf("stopped by %s\n", signal_name());

  // 5. Torque off, final state, numbers.
  std::printf("%s\n", backend->torque_off().c_str());
  if (stats.n) {
    const double secs = std::chrono::duration<double>(Clock::now() - t_start).count();
    std::printf("done: %lld ticks in %.2f s at %.3g Hz; tick work mean %.3f ms, max %.3f ms; act() mean %.3f ms, max %.3f ms; "
                "overruns %llu (worst %.2f ms)\n",
                stats.n, secs, rate, stats.work_sum / static_cast<double>(stats.n), stats.work_max,
                stats.act_sum / static_cast<double>(stats.n), stats.act_max, static_cast<unsigned long long>(loop.stats().overruns),
                ms(loop.stats().worst_overrun));
    std::printf("final: ee (%.4f, %.4f, %.4f) m, gripper %.2f\n", obs.ee_position.x(), obs.ee_position.y(), obs.ee_position.z(),
                obs.gripper);
    if (target) {
      const double d = (obs.ee_position - *target).norm();
      std::printf("target (%.3f, %.3f, %.3f): final distance %.4f m (%s %.3f m)\n", target->x(), target->y(), target->z(), d,
                  d < widowx::demo::reach_radius ? "within" : "not within", widowx::demo::reach_radius);
    }
  }
  if (skipped_ticks > 0) std::printf("bus errors: %lld tick(s) skipped\n", skipped_ticks);
  const std::string s = backend->summary();
  if (!s.empty()) std::printf("%s\n", s.c_str());
  if (!log_path.empty()) {
    write_rows(log_path, backend->goal_rows());
    std::printf("goal log: %s\n", log_path.c_str());
  }
  return status;
}

}  // namespace

int main(int argc, char** argv) {
  try {
    return run(argc, argv);
  } catch (const widowx::UsageError& e) {
    std::fprintf(stderr, "clam-widowx-controller: %s (see --help)\n", e.what());
    return 2;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "clam-widowx-controller: %s\n", e.what());
    return 1;
  }
}
