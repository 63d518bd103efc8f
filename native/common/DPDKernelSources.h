#ifndef OPENMM_DPD_KERNEL_SOURCES_H_
#define OPENMM_DPD_KERNEL_SOURCES_H_

/* The device sources, embedded at build time from common/kernels, common/dpd_noise.h, common/dpd_rigid.h and
   common/dpd_pair.h. */

#include <string>

namespace OpenMMDPD {
struct DPDKernelSources {
    static const std::string preamble, noise, rigid, pair, pairs;
};
} // namespace OpenMMDPD

#endif
