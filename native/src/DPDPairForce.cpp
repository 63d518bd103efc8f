/* DPDPairForce and its ForceImpl: validation, default parameters, dispatch to the kernel. */

#include "openmm_dpd/DPDPairForce.h"
#include "openmm_dpd/DPDPairForceImpl.h"
#include "openmm/OpenMMException.h"
#include "openmm/internal/ContextImpl.h"
#include <algorithm>
#include <cmath>

using namespace OpenMM;
using namespace OpenMMDPD;
using namespace std;

DPDPairForce::DPDPairForce(const vector<int>& type, const vector<int>& body, const vector<int>& pairKey, int numTypes,
                           const vector<double>& gamma, const vector<double>& a, const vector<double>& rCut,
                           bool conservative, double seed, double kT, const vector<double>& zigX,
                           const vector<double>& zigF)
    : type(type), body(body), pairKey(pairKey), numTypes(numTypes), gamma(gamma), a(a), rCut(rCut), zigX(zigX),
      zigF(zigF), conservative(conservative), computeVirial(false), seed(seed), kT(kT) {
    size_t n = type.size();
    if (body.size() != n || pairKey.size() != n)
        throw OpenMMException("DPDPairForce: type, body and pairKey must have one entry per particle");
    size_t tables = (size_t) numTypes * numTypes;
    if (numTypes < 1 || gamma.size() != tables || a.size() != tables || rCut.size() != tables)
        throw OpenMMException("DPDPairForce: gamma, a and rCut must be numTypes x numTypes tables");
    for (size_t i = 0; i < n; i++)
        if (pairKey[i] >= 0 && (type[i] < 0 || type[i] >= numTypes))
            throw OpenMMException("DPDPairForce: a bead's type is outside the tables");
    if (zigX.size() != 129 || zigF.size() != 129)
        throw OpenMMException("DPDPairForce: the ziggurat tables must have 129 entries each");
    if (getMaxCutoff() <= 0)
        throw OpenMMException("DPDPairForce: no pair has a cutoff > 0");
}

int DPDPairForce::addBodyFrame(const vector<int>& frameParticles) {
    if (frameParticles.size() != 3 && frameParticles.size() != 4)
        throw OpenMMException("DPDPairForce: a body frame has 3 or 4 particles");
    frames.push_back(frameParticles);
    return (int) frames.size() - 1;
}

void DPDPairForce::setShearing(bool shearing, double defaultRate) {
    if (!std::isfinite(defaultRate))
        throw OpenMMException("DPDPairForce: the shear rate must be a finite number");
    this->shearing = shearing;
    shearRate = shearing ? defaultRate : 0.0;
}

bool DPDPairForce::getThermostat() const {
    return any_of(gamma.begin(), gamma.end(), [](double g) { return g > 0; });
}

double DPDPairForce::getMaxCutoff() const {
    return *max_element(rCut.begin(), rCut.end());
}

bool DPDPairForce::getLast(Context& context, long long& step, double* virial, vector<Vec3>* forces) {
    DPDPairForceImpl& impl = dynamic_cast<DPDPairForceImpl&>(getImplInContext(context));
    return impl.kernel().getLast(getContextImpl(context), step, virial, forces);
}

ForceImpl* DPDPairForce::createImpl() const {
    return new DPDPairForceImpl(*this);
}

void DPDPairForceImpl::initialize(ContextImpl& context) {
    const System& system = context.getSystem();
    if (owner.getNumParticles() != system.getNumParticles())
        throw OpenMMException("DPDPairForce: its particle count differs from the System's");
    kernel_ = context.getPlatform().createKernel(CalcDPDPairForceKernel::Name(), context);
    kernel().initialize(system, owner);
}

double DPDPairForceImpl::calcForcesAndEnergy(ContextImpl& context, bool includeForces, bool includeEnergy, int groups) {
    if ((groups & (1 << owner.getForceGroup())) != 0)
        return kernel().execute(context, owner, includeForces, includeEnergy);
    return 0.0;
}

map<string, double> DPDPairForceImpl::getDefaultParameters() {
    map<string, double> parameters = {{DPDPairForce::stepParameter(), 0.0},
                                      {DPDPairForce::seedParameter(), owner.getDefaultSeed()},
                                      {DPDPairForce::kTParameter(), owner.getDefaultKT()},
                                      {DPDPairForce::dtParameter(), 0.0},
                                      {DPDPairForce::iterationParameter(), 0.0}};
    if (owner.getShearing())
        parameters[DPDPairForce::shearRateParameter()] = owner.getDefaultShearRate();
    return parameters;
}
