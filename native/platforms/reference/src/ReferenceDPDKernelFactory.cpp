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

#ifdef DPD_CPU_KERNEL
namespace OpenMMDPD {
bool registerCpuDPDKernels(Platform& platform);  // platforms/cpu/src: the CPU platform's threaded kernel
}
#endif

/* Every platform derived from Reference runs this kernel (a factory registered on "Reference"
   alone would not serve "CPU"), except the CPU platform where its threaded kernel was built. */
extern "C" void registerKernelFactories() {
    for (int i = 0; i < Platform::getNumPlatforms(); i++) {
        Platform& platform = Platform::getPlatform(i);
#ifdef DPD_CPU_KERNEL
        if (registerCpuDPDKernels(platform))
            continue;
#endif
        if (dynamic_cast<ReferencePlatform*>(&platform) != nullptr)
            platform.registerKernelFactory(CalcDPDPairForceKernel::Name(), new ReferenceDPDKernelFactory());
    }
}
