// libFuzzer entry point for one fuzz target (CMake: -DCLAM_LIBFUZZER=ON with clang), e.g.
//   build-fuzz/tests/fuzz/libfuzzer_policy_checkpoint -max_total_time=600 corpus/ tests/fixtures/fuzz/checkpoint
// An input that escapes the allowed outcomes throws, which libFuzzer reports as a crash.
#include <cstddef>
#include <cstdint>

#if defined(CLAM_FUZZ_TARGET_lam_checkpoint)
#include "fuzz/lam_target.hpp"
#else
#include "fuzz/targets.hpp"
#endif

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const clam_fuzz::Bytes b(data, data + size);
#if defined(CLAM_FUZZ_TARGET_policy_checkpoint)
  clam_fuzz::policy_checkpoint_target(b);
#elif defined(CLAM_FUZZ_TARGET_lam_checkpoint)
  static const clam_fuzz::ScratchDir dir("libfuzzer_lam");
  clam_fuzz::lam_checkpoint_target(b, dir.file("lam.ckpt"));
#elif defined(CLAM_FUZZ_TARGET_npy)
  static const clam_fuzz::ScratchDir dir("libfuzzer_npy");
  clam_fuzz::npy_target(b, dir.file("x.npy"));
#else
#error "define CLAM_FUZZ_TARGET_<name>"
#endif
  return 0;
}
