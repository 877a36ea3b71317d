#pragma once
// Brackets for code written with Eigen's packet primitives (Eigen::internal::pload, pmadd, ...).
// Eigen's packet types (__m128, __m512 and friends) used as template arguments make GCC warn that
// their attributes are ignored, which is harmless here; Eigen silences the same warning in its own
// headers. Open with CLAM_PACKET_CODE_BEGIN after the includes, close with CLAM_PACKET_CODE_END.
#include <Eigen/Core>

#if defined(__GNUC__) && !defined(__clang__)
#define CLAM_PACKET_CODE_BEGIN _Pragma("GCC diagnostic push") _Pragma("GCC diagnostic ignored \"-Wignored-attributes\"")
#define CLAM_PACKET_CODE_END _Pragma("GCC diagnostic pop")
#else
#define CLAM_PACKET_CODE_BEGIN
#define CLAM_PACKET_CODE_END
#endif
