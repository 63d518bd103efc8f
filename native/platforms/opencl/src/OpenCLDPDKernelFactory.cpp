/* The OpenCL plugin of DPDPairForce: the common-compute kernel on a OpenCLContext. */

#include "CommonDPDKernels.h"
#include "openmm/opencl/OpenCLContext.h"
#include "openmm/opencl/OpenCLNonbondedUtilities.h"
#include "openmm/opencl/OpenCLPlatform.h"

/* The neighbour list rebuilds at the next evaluation (setAtomBlockRange(0, 1) is the range of
   a Context's one device: it changes nothing else). */
static void rebuildNeighbourList(OpenMM::ComputeContext& cc) {
    dynamic_cast<OpenMM::OpenCLContext&>(cc).getNonbondedUtilities().setAtomBlockRange(0.0, 1.0);
}

extern "C" void registerPlatforms() {}

extern "C" void registerKernelFactories() {
    OpenMMDPD::registerCommonDPDKernels<OpenMM::OpenCLPlatform::PlatformData>("OpenCL", rebuildNeighbourList);
}
