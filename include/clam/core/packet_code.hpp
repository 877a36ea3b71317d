#pragma once
// Brackets for code written with Eigen's packet primitives (Eigen::internal::pload, pmadd, ...).
// Eigen's packet types (__m128, __m512 and friends) used as template arguments make GCC warn that
// their attributes are ignored, which is harmless here; Eigen silences the same warning in its own
// headers. Open with CLAM_PACKET_CODE_BEGIN after the includes, close with CLAM_PACKET_CODE_END.
// Also the packet type, lane count and register count such code sizes its tiles by.
#include <Eigen/Core>

#if defined(__GNUC__) && !defined(__clang__)
#define CLAM_PACKET_CODE_BEGIN _Pragma("GCC diagnostic push") _Pragma("GCC diagnostic ignored \"-Wignored-attributes\"")
#define CLAM_PACKET_CODE_END _Pragma("GCC diagnostic pop")
#else
#define CLAM_PACKET_CODE_BEGIN
#define CLAM_PACKET_CODE_END
#endif

CLAM_PACKET_CODE_BEGIN
namespace clam::detail {
// The build's widest packet of T (SSE2, AVX2 or AVX-512), its lanes, and the vector registers.
template <class T>
using PacketOf = typename Eigen::internal::packet_traits<T>::type;
template <class T>
inline constexpr int kPacketLanes = Eigen::internal::unpacket_traits<PacketOf<T>>::size;
inline constexpr int kVectorRegisters = static_cast<int>(EIGEN_ARCH_DEFAULT_NUMBER_OF_REGISTERS);
}  // namespace clam::detail
CLAM_PACKET_CODE_END
