/* The CUDA plugin of DPDPairForce: the common-compute kernel on a CudaContext. */

#include "CommonDPDKernels.h"
#include "openmm/cuda/CudaContext.h"
#include "openmm/cuda/CudaNonbondedUtilities.h"
#include "openmm/cuda/CudaPlatform.h"

extern "C" void registerPlatforms() {}

extern "C" void registerKernelFactories() {
    OpenMMDPD::registerCommonDPDKernels<OpenMM::CudaPlatform::PlatformData, OpenMM::CudaContext>("CUDA");
}
