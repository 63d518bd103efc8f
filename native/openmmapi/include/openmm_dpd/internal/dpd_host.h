#ifndef OPENMM_DPD_HOST_H_
#define OPENMM_DPD_HOST_H_

/* The shared host/device sources (dpd_noise.h, dpd_rigid.h) compiled for the host, in double. */

#include <cmath>
#include <cstdint>

namespace OpenMMDPD {
#define DPD_FN static inline
#define DPD_GLOBAL
#define DPD_U64(x) x##ULL
#define DPD_LOG std::log
#define DPD_EXP std::exp
typedef uint64_t dpd_u64;
typedef double dpd_real;
#include "dpd_noise.h"
#include "dpd_rigid.h"
} // namespace OpenMMDPD

#endif
