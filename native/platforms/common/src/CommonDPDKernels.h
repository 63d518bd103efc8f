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

/* Makes the platform's neighbour list rebuild at the next force evaluation (a platform hook:
   the common NonbondedUtilities has no such call). */
typedef void (*DPDRebuildNeighbourList)(OpenMM::ComputeContext& cc);

class CommonCalcDPDPairForceKernel : public CalcDPDPairForceKernel, private DPDTables {
public:
    bool onHostArrays() const override { return false; }  // the device's arrays
    CommonCalcDPDPairForceKernel(std::string name, const OpenMM::Platform& platform, OpenMM::ComputeContext& cc,
                                 DPDRebuildNeighbourList rebuild)
        : CalcDPDPairForceKernel(name, platform), cc(cc), rebuild(rebuild) {}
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
    /* What one pass of the pair kernel computes: the thermostat's terms too (else the
       conservative alone), the virial, the conservative energy; whether it is the step's
       evaluation (kept for queries and getLast); whether its forces go into OpenMM's buffer. */
    struct Pass {
        bool thermostatTerms, virial, energy, keep, addForces;
        int forceSign = 1;  // of the forces added to OpenMM's buffer
    };
    double pairPass(const DPDStepValues& values, const DPDBox& box, const Pass& pass);
    bool positionsDiffer(OpenMM::ComputeArray& saved);
    bool differ(OpenMM::ComputeKernelImpl& compare);
    bool stateDiffers(OpenMM::ComputeArray& positions, OpenMM::ComputeArray& velocities);
    void keepAcceleration(long long step);
    void upload(const DPDPairForce& force);
    void compile();
    void setBoxArgs(OpenMM::ComputeKernel& kernel, int index, const DPDBox& box);
    void uploadTable(double kT, bool noisy);
    void uploadImages();
    template <class Real4>
    void keepPositionsThroughReorder(OpenMM::ComputeArray& saved, const DPDBox& box);
    friend class DPDReorderWatch;
    OpenMM::ComputeContext& cc;
    DPDRebuildNeighbourList rebuild;
    int numBodies = 0, numSites = 0, threads = 0, blockSize = 0;
    bool compiled = false, shearing = false;
    double tableKT = -1.0;
    bool tableNoisy = false;
    OpenMM::ComputeArray info, table, pairForce, lastForce, virialBuffer, siteVelocity, zigXArray, zigFArray;
    OpenMM::ComputeArray frames, sites, internalIndex, bodyCentre, bodyVelocity, bodyOmega, savedPosq, differs;
    OpenMM::ComputeArray imageY, errorFlag, energyPerThread;
    OpenMM::ComputeArray exclusionStart, exclusionPartner;  // DPDExclusionTable, by original index
    // the predictor's a(t) by original index, the positions it belongs to, the predicted velocities;
    // the a(t) of the last drift (by original index) and its dpd_step
    OpenMM::ComputeArray stepAcceleration, stepPosq, predicted, kickFrom;
    OpenMM::ComputeArray answeredVelm;  // the velocities an evaluation outside a step answers at, by original index
    OpenMM::ComputeArray endPosq, endVelm;  // the state the last step left, by original index
    bool stepEnded = false;
    bool stepValid = false;
    long long stepOfAcceleration = 0, driftStep = -1;
    OpenMM::ComputeKernel invertKernel, bodyKernel, siteKernel, pairKernel, addKernel, addLastKernel, compareKernel;
    OpenMM::ComputeKernel predictKernel, keepKernel, saveKernel, driftKernel, kickKernel;
    OpenMM::ComputeKernel saveVelocitiesKernel, compareStateKernel;
    std::vector<int> hostImageY;  // the y parts of OpenMM's posCellOffsets that imageY holds
    // the last evaluation: whether there is one, its parameters and box
    DPDLastEvaluation last;
};

/* A platform plugin's kernel factory: the common kernel on the platform's first context
   (initialize refuses a Context of several devices). */
template <class PlatformData>
class CommonDPDKernelFactory : public OpenMM::KernelFactory {
public:
    explicit CommonDPDKernelFactory(DPDRebuildNeighbourList rebuild) : rebuild(rebuild) {}
    OpenMM::KernelImpl* createKernelImpl(std::string name, const OpenMM::Platform& platform,
                                         OpenMM::ContextImpl& context) const override {
        PlatformData& data = *static_cast<PlatformData*>(context.getPlatformData());
        if (name == CalcDPDPairForceKernel::Name())
            return new CommonCalcDPDPairForceKernel(name, platform, *data.contexts[0], rebuild);
        throw OpenMM::OpenMMException("the DPD plugin has no kernel " + name);
    }

private:
    DPDRebuildNeighbourList rebuild;
};

/* The neighbour list of a platform's ComputeContext (Context: OpenCLContext, CudaContext,
   HipContext) rebuilds at the next evaluation.  NonbondedUtilities has no public "rebuild"
   call; setAtomBlockRange is its public call for the share of atom blocks a device computes,
   and in the OpenMM this package pins (8.6) every call sets it to rebuild its list (its
   forceRebuildNeighborList; OpenMM's own multi-device split relies on that).
   (0, 1) is the whole range, a one-device Context's own, so nothing else changes.  Were a
   later OpenMM to stop rebuilding there, a wrapped or leaned box would keep a stale list:
   tests/test_native_shear.py::test_the_neighbour_list_follows_a_box_that_leans_further fails
   (checked: with this call removed it fails on both paths). */
template <class Context>
void rebuildNeighbourListOf(OpenMM::ComputeContext& cc) {
    dynamic_cast<Context&>(cc).getNonbondedUtilities().setAtomBlockRange(0.0, 1.0);
}

/* Registers the factory with the platform `name` (its PlatformData and ComputeContext
   classes), where this OpenMM has it: all a platform's plugin does. */
template <class PlatformData, class Context>
void registerCommonDPDKernels(const char* name) {
    try {
        OpenMM::Platform::getPlatformByName(name).registerKernelFactory(
            CalcDPDPairForceKernel::Name(), new CommonDPDKernelFactory<PlatformData>(&rebuildNeighbourListOf<Context>));
    }
    catch (const std::exception&) {
        // no such platform in this OpenMM: nothing to register
    }
}

} // namespace OpenMMDPD

#endif
