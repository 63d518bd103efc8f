#ifndef OPENMM_DPD_COMMON_KERNELS_H_
#define OPENMM_DPD_COMMON_KERNELS_H_

/* The common-compute kernel of DPDPairForce: one implementation for the OpenCL and CUDA
   platforms (each plugin hands it its ComputeContext). */

#include "openmm_dpd/DPDKernels.h"
#include "openmm/KernelFactory.h"
#include "openmm/OpenMMException.h"
#include "openmm/common/ComputeArray.h"
#include "openmm/common/ComputeContext.h"
#include <array>

namespace OpenMMDPD {

class CommonCalcDPDPairForceKernel : public CalcDPDPairForceKernel, private DPDTables {
public:
    CommonCalcDPDPairForceKernel(std::string name, const OpenMM::Platform& platform, OpenMM::ComputeContext& cc)
        : CalcDPDPairForceKernel(name, platform), cc(cc) {}
    void initialize(const OpenMM::System& system, const DPDPairForce& force) override;
    double execute(OpenMM::ContextImpl& context, const DPDPairForce& force, bool includeForces, bool includeEnergy) override;
    void copyParametersToContext(OpenMM::ContextImpl& context, const DPDPairForce& force) override;
    bool getLast(OpenMM::ContextImpl& context, long long& step, double* virial, std::vector<OpenMM::Vec3>* forces) override;

private:
    void upload(const DPDPairForce& force);
    void compile();
    void setBoxArgs(OpenMM::ComputeKernel& kernel, int index, bool full);
    void uploadTable(double kT, bool noisy);
    OpenMM::ComputeContext& cc;
    int numBodies = 0, numSites = 0, threads = 0, blockSize = 0;
    bool compiled = false;
    double tableKT = -1.0;
    bool tableNoisy = false;
    OpenMM::ComputeArray info, table, pairForce, virialBuffer, siteVelocity, zigXArray, zigFArray;
    OpenMM::ComputeArray frames, sites, internalIndex, bodyCentre, bodyVelocity, bodyOmega, savedPosq, differs;
    OpenMM::ComputeKernel invertKernel, bodyKernel, siteKernel, pairKernel, addKernel, compareKernel;
    bool hasLast = false;
    long long lastStep = 0, lastIteration = 0;
};

/* A platform plugin's kernel factory: the common kernel on the platform's first context. */
template <class PlatformData>
class CommonDPDKernelFactory : public OpenMM::KernelFactory {
public:
    OpenMM::KernelImpl* createKernelImpl(std::string name, const OpenMM::Platform& platform,
                                         OpenMM::ContextImpl& context) const override {
        PlatformData& data = *static_cast<PlatformData*>(context.getPlatformData());
        if (name == CalcDPDPairForceKernel::Name())
            return new CommonCalcDPDPairForceKernel(name, platform, *data.contexts[0]);
        throw OpenMM::OpenMMException("the DPD plugin has no kernel " + name);
    }
};

/* Registers the factory with the platform `name`, where this OpenMM has it. */
template <class PlatformData>
void registerCommonDPDKernels(const char* name) {
    try {
        OpenMM::Platform::getPlatformByName(name).registerKernelFactory(CalcDPDPairForceKernel::Name(),
                                                                      new CommonDPDKernelFactory<PlatformData>());
    }
    catch (const std::exception&) {
        // no such platform in this OpenMM: nothing to register
    }
}

} // namespace OpenMMDPD

#endif
