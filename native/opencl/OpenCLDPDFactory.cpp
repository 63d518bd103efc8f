/* The OpenCL plugin of DPDPairForce: the common-compute kernel on an OpenCLContext. */

#include "CommonDPDKernels.h"
#include "openmm/KernelFactory.h"
#include "openmm/OpenMMException.h"
#include "openmm/opencl/OpenCLContext.h"
#include "openmm/opencl/OpenCLPlatform.h"

using namespace OpenMM;
using namespace OpenMMDPD;

namespace {
class OpenCLDPDKernelFactory : public KernelFactory {
public:
    KernelImpl* createKernelImpl(std::string name, const Platform& platform, ContextImpl& context) const override {
        OpenCLPlatform::PlatformData& data = *static_cast<OpenCLPlatform::PlatformData*>(context.getPlatformData());
        if (name == CalcDPDPairForceKernel::Name())
            return new CommonCalcDPDPairForceKernel(name, platform, *data.contexts[0]);
        throw OpenMMException("OpenCLDPDKernelFactory: unknown kernel " + name);
    }
};
} // namespace

extern "C" void registerPlatforms() {}

extern "C" void registerKernelFactories() {
    try {
        Platform::getPlatformByName("OpenCL").registerKernelFactory(CalcDPDPairForceKernel::Name(), new OpenCLDPDKernelFactory());
    }
    catch (const std::exception&) {
        // no OpenCL platform in this OpenMM: nothing to register
    }
}
