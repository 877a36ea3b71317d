// clam/robot/arm/widowx_monitor.hpp - the WidowX driver's monitor thread: every monitor_period it
// acts on a stop signal, runs the watchdog and stops the PWM gripper at its target; every
// health_period it polls every joint, Torque Enable and Hardware Error Status, commands or not, so
// a limp or pushed joint is noticed between commands too. It rides out a noisy line or a short
// stall, and faults (torque off) after communication_timeout without an answer from every servo.
#pragma once

#include <clam/robot/arm/monitor_thread.hpp>
#include <clam/robot/arm/widowx_config.hpp>
#include <clam/robot/arm/widowx_servos.hpp>
#include <clam/robot/errors.hpp>
#include <clam/robot/protocol/control_table.hpp>
#include <clam/robot/protocol/transport.hpp>

#include <chrono>
#include <memory>
#include <mutex>
#include <string>

namespace clam::robot {

class WidowXMonitored : public WidowXServos {
 public:
  /// Start up the arm, then the monitor thread (unless WidowXConfig::start_monitor is false).
  explicit WidowXMonitored(std::unique_ptr<Transport> transport, WidowXConfig config = {})
      : WidowXServos(std::move(transport), std::move(config)) {
    if (cfg_.start_monitor) monitor_.start(cfg_.monitor_period, [this] { monitor_tick(); });
  }
  /// The thread stops before the servo side turns torque off.
  ~WidowXMonitored() { monitor_.stop(); }

 private:
  // ---- the monitor thread ------------------------------------------------------------------------

  /// Every monitor_period: the stop signal, the watchdog, the PWM gripper's push, and every
  /// health_period the health poll.
  void monitor_tick() {
    std::lock_guard lk(bus_m_);
    try {
      handle_shutdown_locked();
      if (watchdog_.expired()) {
        watchdog_.disarm();
        enter_fault_locked(cfg_.safety.on_watchdog, "watchdog: no command for more than " +
                                                        std::to_string(std::chrono::duration_cast<std::chrono::milliseconds>(watchdog_.timeout()).count()) +
                                                        " ms");
      }
      if (torque_ && cfg_.gripper.mode == GripperMode::pwm && gripper_pwm_ != 0) {
        const double present = ticks_to_rad(bus_.read_signed(gripper_id_, reg::present_position));
        const int pwm = gripper_.pwm_for(gripper_target_, present, gripper_pwm_, limits_.gripper_pwm);
        if (pwm != gripper_pwm_) {
          bus_.write(gripper_id_, reg::goal_pwm, static_cast<std::uint32_t>(pwm));
          gripper_pwm_ = pwm;
        }
      }
      if (clock::now() - last_health_ >= cfg_.health_period) {
        last_health_ = clock::now();
        health_poll_locked();
      }
      check_alerts_locked();
    } catch (const std::exception& e) {
      // A noisy line or a short stall is ridden out; silence longer than communication_timeout
      // is not, nor is a failed port or a servo refusing an instruction.
      const auto silent_for = clock::now() - last_comm_ok_;
      if (faulted_) return;
      if (!is_transient_bus_error(e)) {
        enter_fault_locked(cfg_.safety.on_hardware_error, std::string("monitor: ") + e.what());
      } else if (silent_for > cfg_.communication_timeout) {
        enter_fault_locked(cfg_.safety.on_hardware_error,
                           "lost communication with the servos for " +
                               std::to_string(std::chrono::duration_cast<std::chrono::milliseconds>(silent_for).count()) + " ms: " + e.what());
      }
    }
  }

  /// The monitor's periodic check, commands or not: every joint and Torque Enable while torque is
  /// on (a limp or pushed joint is noticed between commands too), Hardware Error Status always.
  void health_poll_locked() {
    if (torque_ && !faulted_) {
      read_state_locked();
      check_torque_locked();
    }
    const auto errs = bus_.sync_read(reg::hardware_error_status.address, 1, wx250s_all_ids);
    last_comm_ok_ = clock::now();  // every servo answered
    for (std::size_t i = 0; i < errs.size(); ++i)
      if (errs[i][0] != 0 && !faulted_)
        enter_fault_locked(cfg_.safety.on_hardware_error, "hardware error on servo ID " + std::to_string(wx250s_all_ids[i]) + " (" +
                                                              wx250s_servo_name(wx250s_all_ids[i]) + "): " + describe_hardware_error(errs[i][0]) +
                                                              " (" + detail::hex_byte(errs[i][0]) + ")");
  }

  clock::time_point last_health_ = clock::now();
  PeriodicThread monitor_;
};

}  // namespace clam::robot
