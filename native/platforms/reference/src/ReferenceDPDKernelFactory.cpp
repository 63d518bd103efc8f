/* The Reference kernel factory of DPDPairForce and its registration: OpenMM calls
   registerKernelFactories() when Platform::loadPluginLibrary loads libOpenMMDPD. */

#include "ReferenceDPDKernels.h"
#include "openmm/OpenMMException.h"
#include "openmm/reference/ReferencePlatform.h"

using namespace OpenMM;
using namespace OpenMMDPD;
using namespace std;

KernelImpl* ReferenceDPDKernelFactory::createKernelImpl(string name, const Platform& platform, ContextImpl& context) const {
    if (name == CalcDPDPairForceKernel::Name())
        return new ReferenceCalcDPDPairForceKernel(name, platform);
    throw OpenMMException("ReferenceDPDKernelFactory: unknown kernel " + name);
}

extern "C" void registerPlatforms() {}

/* Every platform derived from Reference (CPU is one) runs this kernel: a factory registered
   on "Reference" alone would not serve "CPU". */
extern "C" void registerKernelFactories() {
    for (int i = 0; i < Platform::getNumPlatforms(); i++) {
        Platform& platform = Platform::getPlatform(i);
        if (dynamic_cast<ReferencePlatform*>(&platform) != nullptr)
            platform.registerKernelFactory(CalcDPDPairForceKernel::Name(), new ReferenceDPDKernelFactory());
    }
}
