#ifndef OPENMM_DPD_KERNEL_SOURCES_H_
#define OPENMM_DPD_KERNEL_SOURCES_H_

/* The device sources, embedded at build time from common/kernels and common/dpd_noise.h. */

#include <string>

namespace OpenMMDPD {
struct DPDKernelSources {
    static const std::string preamble, noise, pairs;
};
} // namespace OpenMMDPD

#endif
