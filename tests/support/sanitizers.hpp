#pragma once
// Whether this build runs under AddressSanitizer (about 13x slower on the image models): tests
// that train image models pick smaller frames or fewer steps with it, keeping their assertions.
namespace clam::test {
#if defined(__SANITIZE_ADDRESS__)
inline constexpr bool kSanitized = true;
#else
inline constexpr bool kSanitized = false;
#endif
}  // namespace clam::test
