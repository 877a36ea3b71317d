#include "clam_mujoco/frames.hpp"

#include <condition_variable>
#include <cstring>
#include <fstream>
#include <map>
#include <memory>
#include <mutex>
#include <stdexcept>
#include <string>
#include <vector>

#include <xtensor/xnpy.hpp>

#include "clam_mujoco/parallel.hpp"
#include "clam_mujoco/render.hpp"

namespace clam::mujoco {
namespace fs = std::filesystem;

namespace {

// Episodes finish out of order on the workers; their frames are appended strictly in episode
// order. A worker waits before starting an episode `window` or more ahead of the next one to be
// written, which bounds what is held in memory. abort() wakes every waiter after a failure.
class OrderedWriter {
 public:
  OrderedWriter(std::ostream& out, long window, const std::function<void(long)>& on_episode)
      : out_(out), window_(window), on_episode_(on_episode) {}

  void wait_turn(long e) {
    std::unique_lock<std::mutex> lock(mu_);
    cv_.wait(lock, [&] { return aborted_ || e < next_ + window_; });
    if (aborted_) throw std::runtime_error("clam::mujoco: frame rendering stopped (another worker failed)");
  }

  void done(long e, std::vector<std::uint8_t> frames, long length) {
    std::lock_guard<std::mutex> lock(mu_);
    ready_.emplace(e, std::make_pair(std::move(frames), length));
    for (auto it = ready_.find(next_); it != ready_.end(); it = ready_.find(next_)) {
      out_.write(reinterpret_cast<const char*>(it->second.first.data()),
                 static_cast<std::streamsize>(it->second.first.size()));
      if (on_episode_) on_episode_(it->second.second);
      ready_.erase(it);
      ++next_;
    }
    cv_.notify_all();
  }

  void abort() {
    std::lock_guard<std::mutex> lock(mu_);
    aborted_ = true;
    cv_.notify_all();
  }

 private:
  std::ostream& out_;
  long window_;
  const std::function<void(long)>& on_episode_;
  std::mutex mu_;
  std::condition_variable cv_;
  std::map<long, std::pair<std::vector<std::uint8_t>, long>> ready_;
  long next_ = 0;
  bool aborted_ = false;
};

void render_episode(Env& env, const RecordedEpisode& ep, FrameSize size, std::vector<float>& obs,
                    std::vector<std::uint8_t>& frames) {
  const std::size_t od = static_cast<std::size_t>(env.obs_dim()), ad = static_cast<std::size_t>(env.act_dim());
  const std::size_t length = ep.observations.size() / od;
  if (ep.observations.size() != length * od || ep.actions.size() != length * ad)
    throw std::invalid_argument("clam::mujoco: write_frames_npy: an episode's observations (" +
                                std::to_string(ep.observations.size()) + " numbers) and actions (" +
                                std::to_string(ep.actions.size()) + ") do not fit obs_dim " +
                                std::to_string(od) + " and act_dim " + std::to_string(ad));
  frames.resize(length * size.bytes());
  env.reset(ep.env_seed);
  for (std::size_t t = 0; t < length; ++t) {
    env.observation(obs);
    if (std::memcmp(obs.data(), ep.observations.data() + t * od, od * sizeof(float)) != 0)
      throw std::runtime_error("clam::mujoco: replaying the episode of env seed " + std::to_string(ep.env_seed) +
                               " of '" + std::string(env.name()) + "' diverged at step " + std::to_string(t) +
                               ": the env is not deterministic, frames would not match the states");
    env.render(size.width, size.height, std::span<std::uint8_t>(frames.data() + t * size.bytes(), size.bytes()));
    if (t + 1 < length) env.step(ep.actions.subspan(t * ad, ad));
  }
}

}  // namespace

void write_frames_npy(const fs::path& file, std::span<const RecordedEpisode> episodes, const EnvFactory& make_env,
                      FrameSize size, int threads, const std::function<void(long frames)>& on_episode) {
  std::string why;
  if (!rendering_available(&why))
    throw std::runtime_error("clam::mujoco: cannot render frames for '" + file.string() +
                             "': headless rendering unavailable: " + why);
  if (size.width < 1 || size.height < 1)
    throw std::invalid_argument("clam::mujoco: write_frames_npy: bad frame size " + std::to_string(size.width) +
                                "x" + std::to_string(size.height));
  // Every episode's length comes from its observations; obs_dim from a prototype env.
  const auto proto = make_env();
  const std::size_t od = static_cast<std::size_t>(proto->obs_dim());
  std::size_t total = 0;
  for (const auto& ep : episodes) total += ep.observations.size() / od;

  std::ofstream out(file, std::ios::binary | std::ios::trunc);
  if (!out) throw std::runtime_error("clam::mujoco: cannot write '" + file.string() + "'");
  // xtensor's own header writer, so the file is exactly what xt::dump_npy would write.
  const std::vector<std::size_t> shape{total, static_cast<std::size_t>(size.height),
                                       static_cast<std::size_t>(size.width), 3};
  xt::detail::write_header(out, xt::detail::build_typestring<std::uint8_t>(), false, shape);

  const long n = static_cast<long>(episodes.size());
  const int workers = resolve_threads(threads, n);
  OrderedWriter writer(out, 2L * workers, on_episode);
  parallel_jobs(n, workers, [&](int) {
    auto env = std::shared_ptr<Env>(make_env());
    auto obs = std::make_shared<std::vector<float>>(od);
    return [&, env, obs](long e) {
      try {
        writer.wait_turn(e);
        std::vector<std::uint8_t> frames;
        render_episode(*env, episodes[static_cast<std::size_t>(e)], size, *obs, frames);
        const long length = static_cast<long>(frames.size() / size.bytes());
        writer.done(e, std::move(frames), length);
      } catch (...) {
        writer.abort();
        throw;
      }
    };
  });
  out.flush();
  if (!out) throw std::runtime_error("clam::mujoco: writing '" + file.string() + "' failed");
}

}  // namespace clam::mujoco
