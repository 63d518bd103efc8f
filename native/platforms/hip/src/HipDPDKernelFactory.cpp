/* The HIP plugin of DPDPairForce: the common-compute kernel on a HipContext. */

#include "CommonDPDKernels.h"
#include "openmm/hip/HipContext.h"
#include "openmm/hip/HipNonbondedUtilities.h"
#include "openmm/hip/HipPlatform.h"

/* The neighbour list rebuilds at the next evaluation (setAtomBlockRange(0, 1) is the range of
   a Context's one device: it changes nothing else). */
static void rebuildNeighbourList(OpenMM::ComputeContext& cc) {
    dynamic_cast<OpenMM::HipContext&>(cc).getNonbondedUtilities().setAtomBlockRange(0.0, 1.0);
}

extern "C" void registerPlatforms() {}

extern "C" void registerKernelFactories() {
    OpenMMDPD::registerCommonDPDKernels<OpenMM::HipPlatform::PlatformData>("HIP", rebuildNeighbourList);
}
