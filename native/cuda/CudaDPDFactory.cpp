/* The CUDA plugin of DPDPairForce: the common-compute kernel on a CudaContext. */

#include "CommonDPDKernels.h"
#include "openmm/KernelFactory.h"
#include "openmm/OpenMMException.h"
#include "openmm/cuda/CudaContext.h"
#include "openmm/cuda/CudaPlatform.h"

using namespace OpenMM;
using namespace OpenMMDPD;

namespace {
class CudaDPDKernelFactory : public KernelFactory {
public:
    KernelImpl* createKernelImpl(std::string name, const Platform& platform, ContextImpl& context) const override {
        CudaPlatform::PlatformData& data = *static_cast<CudaPlatform::PlatformData*>(context.getPlatformData());
        if (name == CalcDPDPairForceKernel::Name())
            return new CommonCalcDPDPairForceKernel(name, platform, *data.contexts[0]);
        throw OpenMMException("CudaDPDKernelFactory: unknown kernel " + name);
    }
};
} // namespace

extern "C" void registerPlatforms() {}

extern "C" void registerKernelFactories() {
    try {
        Platform::getPlatformByName("CUDA").registerKernelFactory(CalcDPDPairForceKernel::Name(), new CudaDPDKernelFactory());
    }
    catch (const std::exception&) {
        // no CUDA platform in this OpenMM: nothing to register
    }
}
