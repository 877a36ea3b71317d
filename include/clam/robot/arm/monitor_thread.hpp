// clam/robot/arm/monitor_thread.hpp - a thread that runs one function every period until stopped:
// the WidowX driver's monitor (watchdog, shutdown signal, health poll, PWM gripper). Stopping wakes
// it at once instead of waiting out the period.
#pragma once

#include <chrono>
#include <condition_variable>
#include <functional>
#include <mutex>
#include <thread>

namespace clam::robot {

class PeriodicThread {
 public:
  PeriodicThread() = default;
  PeriodicThread(const PeriodicThread&) = delete;
  PeriodicThread& operator=(const PeriodicThread&) = delete;
  ~PeriodicThread() { stop(); }

  /// Call `tick` every `period` (the first call one period from now) on a new thread.
  void start(std::chrono::milliseconds period, std::function<void()> tick) {
    stop();
    stop_ = false;
    thread_ = std::thread([this, period, tick = std::move(tick)] {
      std::unique_lock lk(m_);
      while (!stop_) {
        cv_.wait_for(lk, period, [&] { return stop_; });
        if (stop_) break;
        lk.unlock();
        tick();
        lk.lock();
      }
    });
  }

  /// Ask the thread to finish and wait for it (after its current tick). Idempotent.
  void stop() {
    {
      std::lock_guard lk(m_);
      stop_ = true;
    }
    cv_.notify_all();
    if (thread_.joinable()) thread_.join();
  }

 private:
  std::mutex m_;
  std::condition_variable cv_;
  bool stop_ = true;
  std::thread thread_;
};

}  // namespace clam::robot
