#ifndef OPENMM_DPD_HOST_H_
#define OPENMM_DPD_HOST_H_

/* The shared host/device sources (dpd_noise.h, dpd_rigid.h, dpd_pair.h, dpd_verlet.h) compiled for the host, in double. */

#include <cmath>
#include <cstdint>

namespace OpenMMDPD {
#define DPD_FN static inline
#define DPD_GLOBAL
#define DPD_U64(x) x##ULL
#define DPD_LOG std::log
#define DPD_EXP std::exp
#define DPD_SQRT std::sqrt
#define DPD_FLOOR std::floor
#define DPD_FINITE(x) std::isfinite(x)
typedef uint64_t dpd_u64;
typedef double dpd_real;
typedef double dpd_preal;
#include "dpd_noise.h"
#include "dpd_rigid.h"
#include "dpd_pair.h"
#include "dpd_verlet.h"
} // namespace OpenMMDPD

#endif
