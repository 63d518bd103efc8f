#ifndef OPENMM_DPD_PAIR_FORCE_IMPL_H_
#define OPENMM_DPD_PAIR_FORCE_IMPL_H_

#include "openmm_dpd/DPDKernels.h"
#include "openmm/Kernel.h"
#include "openmm/internal/ForceImpl.h"
#include <map>
#include <string>
#include <vector>

namespace OpenMMDPD {

class DPDPairForceImpl : public OpenMM::ForceImpl {
public:
    explicit DPDPairForceImpl(const DPDPairForce& owner) : owner(owner) {}
    void initialize(OpenMM::ContextImpl& context) override;
    const DPDPairForce& getOwner() const override { return owner; }
    void updateContextState(OpenMM::ContextImpl& context, bool& forcesInvalid) override {}
    double calcForcesAndEnergy(OpenMM::ContextImpl& context, bool includeForces, bool includeEnergy, int groups) override;
    std::map<std::string, double> getDefaultParameters() override;
    std::vector<std::string> getKernelNames() override { return {CalcDPDPairForceKernel::Name()}; }
    void updateParametersInContext(OpenMM::ContextImpl& context);
    CalcDPDPairForceKernel& kernel() { return kernel_.getAs<CalcDPDPairForceKernel>(); }

private:
    const DPDPairForce& owner;
    OpenMM::Kernel kernel_;
    double initialCutoff = 0.0;  // the largest cutoff at initialize: the neighbour list's
    bool initialShearing = false;  // the shearing at initialize: the Context's parameters' and kernels'
};

} // namespace OpenMMDPD

#endif
