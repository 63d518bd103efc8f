/* The OpenCL plugin of DPDPairForce: the common-compute kernel on an OpenCLContext. */

#include "CommonDPDKernels.h"
#include "openmm/opencl/OpenCLContext.h"
#include "openmm/opencl/OpenCLNonbondedUtilities.h"
#include "openmm/opencl/OpenCLPlatform.h"

extern "C" void registerPlatforms() {}

extern "C" void registerKernelFactories() {
    OpenMMDPD::registerCommonDPDKernels<OpenMM::OpenCLPlatform::PlatformData, OpenMM::OpenCLContext>("OpenCL");
}
