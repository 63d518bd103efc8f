/* The CUDA plugin of DPDPairForce: the common-compute kernel on a CudaContext. */

#include "CommonDPDKernels.h"
#include "openmm/cuda/CudaContext.h"
#include "openmm/cuda/CudaNonbondedUtilities.h"
#include "openmm/cuda/CudaPlatform.h"

/* The neighbour list rebuilds at the next evaluation (setAtomBlockRange(0, 1) is the range of
   a Context's one device: it changes nothing else). */
static void rebuildNeighbourList(OpenMM::ComputeContext& cc) {
    dynamic_cast<OpenMM::CudaContext&>(cc).getNonbondedUtilities().setAtomBlockRange(0.0, 1.0);
}

extern "C" void registerPlatforms() {}

extern "C" void registerKernelFactories() {
    OpenMMDPD::registerCommonDPDKernels<OpenMM::CudaPlatform::PlatformData>("CUDA", rebuildNeighbourList);
}
