/* The HIP plugin of DPDPairForce: the common-compute kernel on a HipContext. */

#include "CommonDPDKernels.h"
#include "openmm/hip/HipContext.h"
#include "openmm/hip/HipNonbondedUtilities.h"
#include "openmm/hip/HipPlatform.h"

extern "C" void registerPlatforms() {}

extern "C" void registerKernelFactories() {
    OpenMMDPD::registerCommonDPDKernels<OpenMM::HipPlatform::PlatformData, OpenMM::HipContext>("HIP");
}
