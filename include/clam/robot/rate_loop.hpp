// clam/robot/rate_loop.hpp - a fixed-rate loop on steady_clock that reports overruns.
//
//   RateLoop loop(5.0);             // 5 Hz, the BridgeData control rate
//   while (running) { step(); loop.wait(); }
//
// When a tick's work takes longer than the period, wait() returns false at once and the schedule
// restarts from now: the loop never bursts to "catch up", which would send commands too fast.
#pragma once

#include <clam/core/error.hpp>

#include <chrono>
#include <cstdint>
#include <functional>
#include <stdexcept>
#include <string>
#include <thread>

namespace clam::robot {

struct RateLoopStats {
  std::uint64_t ticks = 0;
  std::uint64_t overruns = 0;
  std::chrono::steady_clock::duration worst_overrun{0};
  std::chrono::steady_clock::duration last_overrun{0};
};

class RateLoop {
 public:
  using clock = std::chrono::steady_clock;
  using OverrunCallback = std::function<void(clock::duration late, std::uint64_t tick)>;

  explicit RateLoop(double hz = 5.0) {
    if (!(hz > 0.0) || hz > 10'000.0) throw clam::ConfigError("RateLoop: rate must be in (0, 10000] Hz, got " + std::to_string(hz));
    period_ = std::chrono::duration_cast<clock::duration>(std::chrono::duration<double>(1.0 / hz));
    next_ = clock::now() + period_;
  }

  /// Sleep until the next tick. Returns true if the tick was on time, false after an overrun.
  bool wait() {
    ++stats_.ticks;
    const auto now = clock::now();
    if (now > next_) {
      const auto late = now - next_;
      ++stats_.overruns;
      stats_.last_overrun = late;
      if (late > stats_.worst_overrun) stats_.worst_overrun = late;
      next_ = now + period_;
      if (on_overrun_) on_overrun_(late, stats_.ticks);
      return false;
    }
    std::this_thread::sleep_until(next_);
    next_ += period_;
    return true;
  }

  /// Restart the schedule from now (after a pause, e.g. a reset move).
  void restart() { next_ = clock::now() + period_; }

  void on_overrun(OverrunCallback cb) { on_overrun_ = std::move(cb); }
  clock::duration period() const noexcept { return period_; }
  double rate_hz() const noexcept { return 1.0 / std::chrono::duration<double>(period_).count(); }
  const RateLoopStats& stats() const noexcept { return stats_; }

 private:
  clock::duration period_{};
  clock::time_point next_{};
  RateLoopStats stats_;
  OverrunCallback on_overrun_;
};

}  // namespace clam::robot
