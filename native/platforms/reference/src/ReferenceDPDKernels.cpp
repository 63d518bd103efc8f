/* Reference kernel of DPDPairForce: a cell list over the beads, each pair once. */

#include "ReferenceDPDKernels.h"
#include "openmm/OpenMMException.h"
#include "openmm/reference/ReferencePlatform.h"
#include <algorithm>
#include <cmath>
#include <cstdint>

#include "openmm_dpd/internal/dpd_host.h"

using namespace OpenMM;
using namespace OpenMMDPD;
using namespace std;

static ReferencePlatform::PlatformData& platformData(ContextImpl& context) {
    return *reinterpret_cast<ReferencePlatform::PlatformData*>(context.getPlatformData());
}

static inline double minimumImage(double d, double length) {
    return d - length * std::round(d / length);
}

void ReferenceCalcDPDPairForceKernel::initialize(const System& system, const DPDPairForce& force) {
    type = force.getTypes();
    body = force.getBodies();
    key = force.getPairKeys();
    read(force);
    frames = force.getBodyFrames();
    beads.clear();
    sites.clear();
    for (int i = 0; i < (int) key.size(); i++) {
        if (key[i] >= 0)
            beads.push_back(i);
        if (body[i] >= 0) {
            if (body[i] >= (int) frames.size())
                throw OpenMMException("DPDPairForce: a site names a body without a frame");
            sites.push_back(i);
        }
    }
}

void ReferenceCalcDPDPairForceKernel::copyParametersToContext(ContextImpl& context, const DPDPairForce& force) {
    initialize(context.getSystem(), force);
    hasLast = false;
}

void ReferenceCalcDPDPairForceKernel::siteVelocities(const vector<Vec3>& x, vector<Vec3>& v, const Vec3& box) const {
    // V and omega: the rigid motion carrying the frame's momentum and angular momentum
    vector<Vec3> centre(frames.size()), velocity(frames.size()), omega(frames.size());
    for (size_t b = 0; b < frames.size(); b++) {
        const vector<int>& frame = frames[b];
        int k = (int) frame.size();
        vector<Vec3> d(k);
        Vec3 mean, vmean;
        for (int p = 0; p < k; p++) {
            Vec3 diff = x[frame[p]] - x[frame[0]];
            for (int q = 0; q < 3; q++)
                diff[q] = minimumImage(diff[q], box[q]);
            d[p] = diff;
            mean += diff;
            vmean += v[frame[p]];
        }
        mean *= 1.0 / k;
        vmean *= 1.0 / k;
        double second[3][3] = {{0}};
        Vec3 momentum;
        for (int p = 0; p < k; p++) {
            d[p] -= mean;
            momentum += d[p].cross(v[frame[p]] - vmean);
            for (int r = 0; r < 3; r++)
                for (int s = 0; s < 3; s++)
                    second[r][s] += d[p][r] * d[p][s];
        }
        double L[3] = {momentum[0], momentum[1], momentum[2]}, w[3];
        dpdAngularVelocity(second, L, w);
        centre[b] = x[frame[0]] + mean;
        velocity[b] = vmean;
        omega[b] = Vec3(w[0], w[1], w[2]);
    }
    for (int i : sites) {
        Vec3 d = x[i] - centre[body[i]];
        for (int q = 0; q < 3; q++)
            d[q] = minimumImage(d[q], box[q]);
        v[i] = velocity[body[i]] + omega[body[i]].cross(d);
    }
}

void ReferenceCalcDPDPairForceKernel::pairs(const vector<Vec3>& x, const vector<Vec3>& v, const Vec3& box,
                                            const DPDStepValues& values, bool computeVirial) {
    double rcMax = *max_element(rCut.begin(), rCut.end());
    int grid[3];
    for (int q = 0; q < 3; q++) {
        grid[q] = (int) std::floor(box[q] / rcMax);
        if (grid[q] < 3)
            grid[q] = 1;  // searched as one layer with minimum image
    }
    int numCells = grid[0] * grid[1] * grid[2];
    vector<int> cellStart(numCells + 1, 0), cellOf(beads.size()), order(beads.size());
    for (size_t n = 0; n < beads.size(); n++) {
        int cell = 0;
        for (int q = 0; q < 3; q++) {
            double w = x[beads[n]][q] - box[q] * std::floor(x[beads[n]][q] / box[q]);
            int c = (int) (w * grid[q] / box[q]);
            cell = cell * grid[q] + max(0, min(c, grid[q] - 1));
        }
        cellOf[n] = cell;
        cellStart[cell + 1]++;
    }
    for (int c = 0; c < numCells; c++)
        cellStart[c + 1] += cellStart[c];
    vector<int> fill(cellStart.begin(), cellStart.end() - 1);
    for (size_t n = 0; n < beads.size(); n++)
        order[fill[cellOf[n]]++] = beads[n];
    vector<array<int, 3> > offsets;  // the half shell: offsets after (0, 0, 0)
    int reach[3];
    for (int q = 0; q < 3; q++)
        reach[q] = grid[q] >= 3 ? 1 : 0;
    for (int ox = -reach[0]; ox <= reach[0]; ox++)
        for (int oy = -reach[1]; oy <= reach[1]; oy++)
            for (int oz = -reach[2]; oz <= reach[2]; oz++)
                if (ox > 0 || (ox == 0 && (oy > 0 || (oy == 0 && oz > 0))))
                    offsets.push_back({ox, oy, oz});
    dpd_u64 stepKey = dpdStepKey((dpd_u64) values.seed, (dpd_u64) values.step);
    vector<double> sigma = sigmaTable(gamma, values.kT, values.noisy());
    double invSqrtDt = values.invSqrtDt();
    lastVirial.fill(0.0);
    auto pair = [&](int i, int j) {
        double d[3];
        for (int q = 0; q < 3; q++)
            d[q] = minimumImage(x[i][q] - x[j][q], box[q]);
        double r2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
        int t = type[i] * numTypes + type[j];
        double rc = rCut[t];
        if (r2 >= rc * rc || r2 == 0.0 || (body[i] >= 0 && body[i] == body[j]))
            return;
        double r = std::sqrt(r2);
        double invR = 1.0 / r;
        double e[3] = {d[0] * invR, d[1] * invR, d[2] * invR};
        double w = 1.0 - r / rc;
        double eDotV = e[0] * (v[i][0] - v[j][0]) + e[1] * (v[i][1] - v[j][1]) + e[2] * (v[i][2] - v[j][2]);
        int lo = min(key[i], key[j]), hi = max(key[i], key[j]);
        double theta = dpdGaussian(stepKey, (dpd_u64) lo, (dpd_u64) hi, zigX.data(), zigF.data());
        double fDR = (-gamma[t] * w * eDotV + sigma[t] * theta * invSqrtDt) * w;
        double fC = a[t] * w;
        double f = conservative ? fDR + fC : fDR;
        Vec3 force(f * e[0], f * e[1], f * e[2]);
        lastForces[i] += force;
        lastForces[j] -= force;
        if (computeVirial) {
            double ee[6] = {e[0] * e[0], e[1] * e[1], e[2] * e[2], e[0] * e[1], e[0] * e[2], e[1] * e[2]};
            for (int q = 0; q < 6; q++) {
                lastVirial[q] += fC * r * ee[q];
                lastVirial[6 + q] += fDR * r * ee[q];
            }
        }
    };
    for (int cx = 0; cx < grid[0]; cx++)
        for (int cy = 0; cy < grid[1]; cy++)
            for (int cz = 0; cz < grid[2]; cz++) {
                int c = (cx * grid[1] + cy) * grid[2] + cz;
                for (int s = cellStart[c]; s < cellStart[c + 1]; s++) {
                    int i = order[s];
                    for (int u = s + 1; u < cellStart[c + 1]; u++)
                        pair(i, order[u]);
                    for (const array<int, 3>& o : offsets) {
                        int nx = (cx + o[0] + grid[0]) % grid[0];
                        int ny = (cy + o[1] + grid[1]) % grid[1];
                        int nz = (cz + o[2] + grid[2]) % grid[2];
                        int nc = (nx * grid[1] + ny) * grid[2] + nz;
                        for (int u = cellStart[nc]; u < cellStart[nc + 1]; u++)
                            pair(i, order[u]);
                    }
                }
            }
}

double ReferenceCalcDPDPairForceKernel::execute(ContextImpl& context, const DPDPairForce& force, bool includeForces,
                                                bool includeEnergy) {
    ReferencePlatform::PlatformData& data = platformData(context);
    vector<Vec3>& positions = *data.positions;
    vector<Vec3>& contextForces = *data.forces;
    DPDStepValues values = DPDStepValues::read(context);
    if (hasLast && values.step == lastStep && values.iteration == lastIteration && positions == lastPositions) {
        // a query between steps: the forces of the step itself, not those at other velocities
        for (size_t i = 0; i < positions.size(); i++)
            contextForces[i] += lastForces[i];
        return 0.0;
    }
    if (!frames.empty())
        context.computeVirtualSites();  // OpenMM's CustomIntegrator places sites only at the step's end
    Vec3 boxA, boxB, boxC;
    context.getPeriodicBoxVectors(boxA, boxB, boxC);
    if (boxA[1] != 0 || boxA[2] != 0 || boxB[0] != 0 || boxB[2] != 0 || boxC[0] != 0 || boxC[1] != 0)
        throw OpenMMException("the DPD pair force needs a rectangular periodic box");
    Vec3 box(boxA[0], boxB[1], boxC[2]);
    lastForces.assign(positions.size(), Vec3());
    lastVirial.fill(0.0);
    if (thermostat || conservative) {
        vector<Vec3> velocities = *data.velocities;
        if (!sites.empty())
            siteVelocities(positions, velocities, box);
        pairs(positions, velocities, box, values, force.getComputeVirial());
    }
    for (size_t i = 0; i < positions.size(); i++)
        contextForces[i] += lastForces[i];
    hasLast = true;
    lastStep = values.step;
    lastIteration = values.iteration;
    lastPositions = positions;
    return 0.0;
}

bool ReferenceCalcDPDPairForceKernel::getLast(ContextImpl& context, long long& step, double* virial, vector<Vec3>* forces) {
    if (!hasLast)
        return false;
    step = lastStep;
    for (int q = 0; q < 12; q++)
        virial[q] = lastVirial[q];
    if (forces != nullptr)
        *forces = lastForces;
    return true;
}
