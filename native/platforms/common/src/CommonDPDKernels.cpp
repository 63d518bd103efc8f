/* Host side of the common-compute kernel of DPDPairForce. */

#include "CommonDPDKernels.h"
#include "DPDKernelSources.h"
#include "openmm/OpenMMException.h"
#include "openmm/common/ContextSelector.h"
#include "openmm/common/NonbondedUtilities.h"
#include "openmm/common/IntegrationUtilities.h"
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <map>

#include "openmm_dpd/internal/dpd_host.h"

using namespace OpenMM;
using namespace OpenMMDPD;
using namespace std;

/* Initializes `array` with `size` elements, or resizes it if it has another size; true if it
   changed (kernels holding it then need their arguments set again). */
static bool ensureArray(ComputeContext& cc, ComputeArray& array, int size, int elementSize, const string& name) {
    if (!array.isInitialized()) {
        array.initialize(cc, size, elementSize, name);
        return true;
    }
    if ((int) array.getSize() == size)
        return false;
    array.resize(size);
    return true;
}

void CommonCalcDPDPairForceKernel::initialize(const System& system, const DPDPairForce& force) {
    ContextSelector selector(cc);
    // the neighbour list only: an interaction without source, as OpenMM's DPDIntegrator does
    cc.getNonbondedUtilities().addInteraction(true, true, false, force.getMaxCutoff(), vector<vector<int> >(), "",
                                              force.getForceGroup());
    int n = system.getNumParticles();
    bool doubles = cc.getUseDoublePrecision() || cc.getUseMixedPrecision();
    int mixedSize = doubles ? sizeof(double) : sizeof(float);
    info.initialize<mm_int4>(cc, n, "dpdInfo");
    zigXArray.initialize(cc, 129, mixedSize, "dpdZigguratX");
    zigFArray.initialize(cc, 129, mixedSize, "dpdZigguratF");
    pairForce.initialize<long long>(cc, 3 * cc.getPaddedNumAtoms(), "dpdPairForce");
    virialBuffer.initialize<long long>(cc, 12, "dpdVirial");
    siteVelocity.initialize(cc, max(n, 1), 4 * mixedSize, "dpdSiteVelocity");
    savedPosq.initialize(cc, cc.getPaddedNumAtoms(), 4 * (cc.getUseDoublePrecision() ? sizeof(double) : sizeof(float)),
                         "dpdSavedPosq");
    differs.initialize<int>(cc, 1, "dpdDiffers");
    upload(force);
}

void CommonCalcDPDPairForceKernel::copyParametersToContext(ContextImpl& context, const DPDPairForce& force) {
    ContextSelector selector(cc);
    upload(force);
    hasLast = false;
}

void CommonCalcDPDPairForceKernel::upload(const DPDPairForce& force) {
    int oldTypes = numTypes, oldSites = numSites, oldBodies = numBodies;
    bool oldConservative = conservative;
    read(force);
    int n = (int) force.getTypes().size();
    vector<mm_int4> infoVec(n);
    vector<mm_int2> siteVec;
    for (int i = 0; i < n; i++) {
        infoVec[i] = mm_int4(max(force.getTypes()[i], 0), force.getBodies()[i], force.getPairKeys()[i], 0);
        if (force.getBodies()[i] >= 0)
            siteVec.push_back(mm_int2(i, force.getBodies()[i]));
    }
    info.upload(infoVec);
    bool doubles = cc.getUseDoublePrecision() || cc.getUseMixedPrecision();
    int realSize = cc.getUseDoublePrecision() ? sizeof(double) : sizeof(float);
    int mixedSize = doubles ? sizeof(double) : sizeof(float);
    bool changed = ensureArray(cc, table, numTypes * numTypes, 4 * realSize, "dpdTable");
    zigXArray.upload(zigX, true);
    zigFArray.upload(zigF, true);
    numSites = (int) siteVec.size();
    numBodies = (int) force.getBodyFrames().size();
    if (numSites > 0) {
        vector<mm_int4> frameVec;
        for (const vector<int>& f : force.getBodyFrames())
            frameVec.push_back(mm_int4(f[0], f[1], f[2], f.size() == 4 ? f[3] : -1));
        changed |= ensureArray(cc, frames, numBodies, sizeof(mm_int4), "dpdFrames");
        frames.upload(frameVec);
        changed |= ensureArray(cc, sites, numSites, sizeof(mm_int2), "dpdSites");
        sites.upload(siteVec);
        changed |= ensureArray(cc, internalIndex, n, sizeof(int), "dpdInternalIndex");
        changed |= ensureArray(cc, bodyCentre, numBodies, 4 * mixedSize, "dpdBodyCentre");
        changed |= ensureArray(cc, bodyVelocity, numBodies, 4 * mixedSize, "dpdBodyVelocity");
        changed |= ensureArray(cc, bodyOmega, numBodies, 4 * mixedSize, "dpdBodyOmega");
    }
    tableKT = -1.0;  // upload the table at the next evaluation
    // the program is specialised on the number of types and the conservative flag, and its
    // kernels hold the arrays: compile again where either changed
    if (changed || numTypes != oldTypes || conservative != oldConservative || numSites != oldSites || numBodies != oldBodies)
        compiled = false;
}

void CommonCalcDPDPairForceKernel::compile() {
    NonbondedUtilities& nb = cc.getNonbondedUtilities();
    map<string, string> defines;
    defines["NUM_TYPES"] = cc.intToString(numTypes);
    defines["NUM_ATOMS"] = cc.intToString(cc.getNumAtoms());
    defines["PADDED_NUM_ATOMS"] = cc.intToString(cc.getPaddedNumAtoms());
    defines["NUM_BLOCKS"] = cc.intToString(cc.getNumAtomBlocks());
    defines["TILE_SIZE"] = cc.intToString(ComputeContext::TileSize);
    if (conservative)
        defines["CONSERVATIVE"] = "1";
    ComputeProgram program = cc.compileProgram(DPDKernelSources::preamble + DPDKernelSources::noise + DPDKernelSources::rigid +
                                                 DPDKernelSources::pairs, defines);
    invertKernel = program->createKernel("dpdInvertIndex");
    bodyKernel = program->createKernel("dpdBodyMotion");
    siteKernel = program->createKernel("dpdSiteVelocities");
    pairKernel = program->createKernel("dpdPairs");
    addKernel = program->createKernel("dpdAddForces");
    compareKernel = program->createKernel("dpdComparePositions");
    if (numSites > 0) {
        invertKernel->addArg(cc.getAtomIndexArray());
        invertKernel->addArg(internalIndex);
        bodyKernel->addArg(numBodies);
        bodyKernel->addArg(frames);
        bodyKernel->addArg(internalIndex);
        bodyKernel->addArg(cc.getPosq());
        bodyKernel->addArg(cc.getVelm());
        bodyKernel->addArg(bodyCentre);
        bodyKernel->addArg(bodyVelocity);
        bodyKernel->addArg(bodyOmega);
        bodyKernel->addArg();
        bodyKernel->addArg();
        siteKernel->addArg(numSites);
        siteKernel->addArg(sites);
        siteKernel->addArg(internalIndex);
        siteKernel->addArg(cc.getPosq());
        siteKernel->addArg(bodyCentre);
        siteKernel->addArg(bodyVelocity);
        siteKernel->addArg(bodyOmega);
        siteKernel->addArg(siteVelocity);
        siteKernel->addArg();
        siteKernel->addArg();
    }
    pairKernel->addArg(cc.getPosq());
    pairKernel->addArg(cc.getVelm());
    pairKernel->addArg(cc.getAtomIndexArray());
    pairKernel->addArg(info);
    pairKernel->addArg(siteVelocity);
    pairKernel->addArg(table);
    pairKernel->addArg(pairForce);
    pairKernel->addArg(virialBuffer);
    for (int k = 0; k < 2; k++)
        pairKernel->addArg();  // step key, 1/sqrt(dt)
    pairKernel->addArg(zigXArray);
    pairKernel->addArg(zigFArray);
    pairKernel->addArg();  // compute the virial
    pairKernel->addArg(nb.getExclusionTiles());
    pairKernel->addArg((int) nb.getExclusionTiles().getSize());
    pairKernel->addArg(nb.getInteractingTiles());
    pairKernel->addArg(nb.getInteractionCount());
    pairKernel->addArg(nb.getInteractingAtoms());
    pairKernel->addArg();  // the list's capacity
    for (int k = 0; k < 5; k++)
        pairKernel->addArg();
    addKernel->addArg(pairForce);
    addKernel->addArg(cc.getLongForceBuffer());
    compareKernel->addArg(cc.getPosq());
    compareKernel->addArg(savedPosq);
    compareKernel->addArg(differs);
    blockSize = max(ComputeContext::TileSize, nb.getForceThreadBlockSize());
    threads = max(2 * nb.getNumForceThreadBlocks() * blockSize, blockSize);
    compiled = true;
}

void CommonCalcDPDPairForceKernel::setBoxArgs(ComputeKernel& kernel, int index, bool full) {
    Vec3 a, b, c;
    cc.getPeriodicBoxVectors(a, b, c);
    if (a[1] != 0 || a[2] != 0 || b[0] != 0 || b[2] != 0 || c[0] != 0 || c[1] != 0)
        throw OpenMMException("the DPD pair force needs a rectangular periodic box");
    int count = full ? 5 : 2;
    if (cc.getUseDoublePrecision()) {
        mm_double4 values[5] = {mm_double4(a[0], b[1], c[2], 0), mm_double4(1 / a[0], 1 / b[1], 1 / c[2], 0),
                                mm_double4(a[0], a[1], a[2], 0), mm_double4(b[0], b[1], b[2], 0), mm_double4(c[0], c[1], c[2], 0)};
        for (int k = 0; k < count; k++)
            kernel->setArg(index + k, values[k]);
    }
    else {
        mm_float4 values[5] = {mm_float4(a[0], b[1], c[2], 0), mm_float4(1 / (float) a[0], 1 / (float) b[1], 1 / (float) c[2], 0),
                               mm_float4(a[0], a[1], a[2], 0), mm_float4(b[0], b[1], b[2], 0), mm_float4(c[0], c[1], c[2], 0)};
        for (int k = 0; k < count; k++)
            kernel->setArg(index + k, values[k]);
    }
}

void CommonCalcDPDPairForceKernel::uploadTable(double kT, bool noisy) {
    if (kT == tableKT && noisy == tableNoisy)
        return;
    vector<double> sigma = sigmaTable(gamma, kT, noisy);
    vector<double> values;
    for (int k = 0; k < numTypes * numTypes; k++)
        values.insert(values.end(), {gamma[k], sigma[k], a[k], rCut[k]});
    if (cc.getUseDoublePrecision())
        table.upload(values.data());
    else {
        vector<float> single(values.begin(), values.end());
        table.upload(single.data());
    }
    tableKT = kT;
    tableNoisy = noisy;
}

double CommonCalcDPDPairForceKernel::execute(ContextImpl& context, const DPDPairForce& force, bool includeForces,
                                             bool includeEnergy) {
    ContextSelector selector(cc);
    if (!compiled)
        compile();
    DPDStepValues values = DPDStepValues::read(context);
    int addThreads = 3 * cc.getPaddedNumAtoms();
    if (hasLast && values.step == lastStep && values.iteration == lastIteration) {
        // a query between steps gets the forces of the step itself, if nothing has moved
        int flag = 0;
        differs.upload(&flag);
        compareKernel->execute(cc.getNumAtoms());
        differs.download(&flag);
        if (flag == 0) {
            addKernel->execute(addThreads);
            return 0.0;
        }
    }
    bool doubles = cc.getUseDoublePrecision() || cc.getUseMixedPrecision();
    cc.clearBuffer(pairForce);
    bool computeVirial = force.getComputeVirial();
    cc.clearBuffer(virialBuffer);
    if (thermostat || conservative) {
        if (numSites > 0) {
            // the sites are where the step's ConstrainPositions put them; give them V + omega x d
            invertKernel->execute(cc.getNumAtoms());
            setBoxArgs(bodyKernel, 8, false);
            bodyKernel->execute(numBodies);
            setBoxArgs(siteKernel, 8, false);
            siteKernel->execute(numSites);
        }
        uploadTable(values.kT, values.noisy());
        unsigned long long stepKey = dpdStepKey(values.seed, (dpd_u64) values.step);
        pairKernel->setArg(8, (unsigned long long) stepKey);
        if (doubles)
            pairKernel->setArg(9, values.invSqrtDt());
        else
            pairKernel->setArg(9, (float) values.invSqrtDt());
        pairKernel->setArg(12, (int) computeVirial);
        pairKernel->setArg(18, (unsigned int) cc.getNonbondedUtilities().getInteractingTiles().getSize());
        setBoxArgs(pairKernel, 19, true);
        pairKernel->execute(threads, blockSize);
    }
    addKernel->execute(addThreads);
    cc.getPosq().copyTo(savedPosq);
    hasLast = true;
    lastStep = values.step;
    lastIteration = values.iteration;
    return 0.0;
}

bool CommonCalcDPDPairForceKernel::getLast(ContextImpl& context, long long& step, double* virial, vector<Vec3>* forces) {
    if (!hasLast)
        return false;
    ContextSelector selector(cc);
    const double scale = 1.0 / (double) 0x100000000LL;
    step = lastStep;
    vector<long long> v(12);
    virialBuffer.download(v);
    for (int q = 0; q < 12; q++)
        virial[q] = scale * v[q];
    if (forces != nullptr) {
        vector<long long> f;
        pairForce.download(f);
        vector<int> order;
        cc.getAtomIndexArray().download(order);
        int padded = cc.getPaddedNumAtoms();
        forces->assign(cc.getNumAtoms(), Vec3());
        for (int i = 0; i < cc.getNumAtoms(); i++)
            (*forces)[order[i]] = Vec3(scale * f[i], scale * f[i + padded], scale * f[i + 2 * padded]);
    }
    return true;
}
