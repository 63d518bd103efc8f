/* The CPU platform's kernel factory of DPDPairForce and its registration. */

#include "CpuDPDKernels.h"
#include "openmm/OpenMMException.h"
#include "CpuPlatform.h"

using namespace OpenMM;
using namespace OpenMMDPD;
using namespace std;

KernelImpl* CpuDPDKernelFactory::createKernelImpl(string name, const Platform& platform, ContextImpl& context) const {
    if (name == CalcDPDPairForceKernel::Name())
        return new CpuCalcDPDPairForceKernel(name, platform);
    throw OpenMMException("CpuDPDKernelFactory: unknown kernel " + name);
}

bool OpenMMDPD::registerCpuDPDKernels(Platform& platform) {
    if (dynamic_cast<CpuPlatform*>(&platform) == nullptr)
        return false;
    platform.registerKernelFactory(CalcDPDPairForceKernel::Name(), new CpuDPDKernelFactory());
    return true;
}
