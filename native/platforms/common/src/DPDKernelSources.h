#ifndef OPENMM_DPD_KERNEL_SOURCES_H_
#define OPENMM_DPD_KERNEL_SOURCES_H_

/* The device sources, embedded at build time from kernels/ and openmm_dpd/internal/dpd_noise.h, dpd_rigid.h,
   dpd_pair.h and dpd_verlet.h. */

#include <string>

namespace OpenMMDPD {
struct DPDKernelSources {
    static const std::string preamble, noise, rigid, pair, verlet, pairs;
};
} // namespace OpenMMDPD

#endif
