#pragma once
// The run-time interface a controller calls every tick: observation in, action out.
// Implementations allocate nothing in act() after construction.
#include <cstdint>
#include <span>
#include <string>

#include "../core/error.hpp"
#include "../core/tensor.hpp"

namespace clam {

template <class T = float>
class ActionPolicy {
 public:
  virtual ~ActionPolicy() = default;
  virtual Index obs_dim() const = 0;
  virtual Index act_dim() const = 0;
  // Writes act_dim() values into `action` for the raw (unnormalised) observation.
  virtual void act(std::span<const T> observation, std::span<T> action) = 0;
  // Image policies: whether act() takes a camera frame (H*W*C uint8 bytes, (row, column,
  // channel) order) instead of a state vector; obs_dim() is then H*W*C.
  virtual bool takes_frames() const { return false; }
  virtual void act(std::span<const std::uint8_t> frame, std::span<T> action) {
    (void)frame;
    (void)action;
    throw ShapeError("ActionPolicy::act: this policy reads state vectors of " + std::to_string(obs_dim()) + " values, not image frames");
  }
  // Called at the start of an episode (drops a pending action chunk).
  virtual void reset() {}
};

}  // namespace clam
