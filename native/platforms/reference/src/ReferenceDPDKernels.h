#ifndef OPENMM_DPD_REFERENCE_KERNELS_H_
#define OPENMM_DPD_REFERENCE_KERNELS_H_

/* The Reference-platform kernel of DPDPairForce (C++, double precision, one thread); it also
   serves the CPU platform, which derives from Reference. */

#include "openmm_dpd/DPDKernels.h"
#include "openmm/KernelFactory.h"
#include <array>

namespace OpenMMDPD {

class ReferenceCalcDPDPairForceKernel : public CalcDPDPairForceKernel, private DPDTables {
public:
    ReferenceCalcDPDPairForceKernel(std::string name, const OpenMM::Platform& platform)
        : CalcDPDPairForceKernel(name, platform) {}
    void initialize(const OpenMM::System& system, const DPDPairForce& force) override;
    double execute(OpenMM::ContextImpl& context, const DPDPairForce& force, bool includeForces, bool includeEnergy) override;
    double executeConservative(OpenMM::ContextImpl& context, const DPDPairForce& force, int forceSign) override;
    void copyParametersToContext(OpenMM::ContextImpl& context, const DPDPairForce& force) override;
    bool getLast(OpenMM::ContextImpl& context, long long& step, double* virial, std::vector<OpenMM::Vec3>* forces) override;
    bool hasStepAcceleration(OpenMM::ContextImpl& context) override;
    void setStepAcceleration(OpenMM::ContextImpl& context, const std::vector<OpenMM::Vec3>& acceleration) override;
    void drift(OpenMM::ContextImpl& context, const DPDStepValues& values) override;
    void kick(OpenMM::ContextImpl& context, const DPDStepValues& values) override;
    void markStepEnd(OpenMM::ContextImpl& context) override;
    bool leftAsStepEnded(OpenMM::ContextImpl& context) override;

private:
    void siteVelocities(const std::vector<OpenMM::Vec3>& x, std::vector<OpenMM::Vec3>& v, const DPDBox& box) const;
    DPDBox checkedBox(OpenMM::ContextImpl& context) const;
    void pairs(const std::vector<OpenMM::Vec3>& x, const std::vector<OpenMM::Vec3>& v, const DPDBox& box,
               const DPDStepValues& values, bool thermostatTerms, std::vector<OpenMM::Vec3>& forces, double* virial,
               double* energy) const;
    std::vector<int> beads, type, body, key, sites;
    std::vector<double> masses;
    DPDStepAcceleration stepAcceleration;
    std::vector<std::vector<int> > frames;
    // the last evaluation: its key (parameters, positions, box, the velocities it answers
    // at), forces and virial
    DPDLastEvaluation last;
    std::vector<OpenMM::Vec3> lastPositions, lastVelocities, lastForces;
    DPDStepEnd stepEnd;
    std::array<double, 12> lastVirial{};
};

class ReferenceDPDKernelFactory : public OpenMM::KernelFactory {
public:
    OpenMM::KernelImpl* createKernelImpl(std::string name, const OpenMM::Platform& platform, OpenMM::ContextImpl& context) const override;
};

} // namespace OpenMMDPD

#endif
