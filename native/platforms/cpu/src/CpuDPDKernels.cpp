/* CPU-platform kernel of DPDPairForce: see CpuDPDKernels.h. */

#include "CpuDPDKernels.h"
#include "openmm/OpenMMException.h"
#include "openmm/reference/ReferencePlatform.h"
#include "CpuPlatform.h"
#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdint>

#include "dpd_host.h"

using namespace OpenMM;
using namespace OpenMMDPD;
using namespace std;

namespace {

/* Thread t's share [begin, end) of n items: contiguous, in order. */
inline void chunk(int t, int numThreads, int n, int& begin, int& end) {
    begin = (int) ((long long) n * t / numThreads);
    end = (int) ((long long) n * (t + 1) / numThreads);
}

/* The Lees–Edwards minimum image of d (dpd_pair.h); returns n_y. */
inline double image(double* d, const DPDBox& box) {
    return dpdShearedImage(&d[0], &d[1], &d[2], box.lx, box.ly, box.lz, 1.0 / box.lx, 1.0 / box.ly, 1.0 / box.lz,
                           box.tilt);
}

/*
 * A bead folded into the box by the lattice (first along b, so that a fold across y also
 * shifts x by the tilt) and its cell of the fractional coordinates; imagesY: how many box
 * vectors b it was moved down.  The operations of openmm_dpd/_kernels.py (_bin_into_cells).
 */
inline int fold(const Vec3& p, const CpuCalcDPDPairForceKernel::Geometry& g, double& x, double& y, double& z,
                double& imagesY) {
    y = p[1];
    imagesY = std::floor(y / g.ly);
    y -= g.ly * imagesY;
    if (y >= g.ly) {  // floor can round a tiny negative up to exactly L
        y -= g.ly;
        imagesY += 1;
    }
    x = p[0] - g.tilt * imagesY;
    double lean = g.tilt * y / g.ly;
    x = x - g.lx * std::floor((x - lean) / g.lx);
    if (x - lean >= g.lx)
        x -= g.lx;
    z = p[2] - g.lz * std::floor(p[2] / g.lz);
    if (z >= g.lz)
        z -= g.lz;
    double scaled[3] = {(x - lean) * g.grid[0] / g.lx, y * g.grid[1] / g.ly, z * g.grid[2] / g.lz};
    int cell = 0;
    for (int q = 0; q < 3; q++) {
        int k = std::isfinite(scaled[q]) ? (int) scaled[q] : 0;  // a NaN bead: its pairs report it
        cell = cell * g.grid[q] + max(0, min(k, g.grid[q] - 1));
    }
    return cell;
}

} // namespace

void CpuCalcDPDPairForceKernel::initialize(const System& system, const DPDPairForce& force) {
    type = force.getTypes();
    body = force.getBodies();
    key = force.getPairKeys();
    read(force);
    rcMax = force.getMaxCutoff();
    for (const vector<int>& frame : force.getBodyFrames())
        frames.push_back({frame[0], frame[1], frame[2], frame.size() == 4 ? frame[3] : -1});
    siteIndex.assign(key.size(), -1);
    for (int i = 0; i < (int) key.size(); i++) {
        if (key[i] >= 0)
            beads.push_back(i);
        if (body[i] >= 0) {
            if (body[i] >= (int) frames.size())
                throw OpenMMException("DPDPairForce: a site names a body without a frame");
            siteIndex[i] = (int) sites.size();
            sites.push_back(i);
        }
    }
    for (size_t t = 0; t < gamma.size(); t++)
        table.push_back(Entry{gamma[t], 0.0, a[t], rCut[t], rCut[t] * rCut[t]});
    motion.assign(9 * frames.size(), 0.0);
    int numBeads = (int) beads.size();
    for (vector<double>* array : {&px, &py, &pz, &vx, &vy, &vz, &fx, &fy, &fz})
        array->assign(numBeads, 0.0);
    for (vector<int>* array : {&cellOf, &order, &typ, &bod, &nkey, &particle})
        array->assign(numBeads, 0);
}

void CpuCalcDPDPairForceKernel::bodyMotion(const vector<Vec3>& x, const vector<Vec3>& v, const DPDBox& box, int begin,
                                           int end) {
    for (int b = begin; b < end; b++) {
        const array<int, 4>& frame = frames[b];
        int count = frame[3] < 0 ? 3 : 4;
        double d[4][3], u[4][3], mean[3], vmean[3], w[3];
        for (int p = 0; p < count; p++) {
            for (int q = 0; q < 3; q++) {
                d[p][q] = x[frame[p]][q] - x[frame[0]][q];
                u[p][q] = v[frame[p]][q];
            }
            image(d[p], box);
        }
        dpdFrameMotion(count, d, u, mean, vmean, w);
        double* out = &motion[9 * b];
        for (int q = 0; q < 3; q++) {
            out[q] = x[frame[0]][q] + mean[q];
            out[3 + q] = vmean[q];
            out[6 + q] = w[q];
        }
    }
}

void CpuCalcDPDPairForceKernel::bin(ThreadPool& threads, const vector<Vec3>& x, const vector<Vec3>& v, const DPDBox& box) {
    const Geometry& g = geometry;
    int numThreads = threads.getNumThreads();
    int numBeads = (int) beads.size();
    int numCells = g.grid[0] * g.grid[1] * g.grid[2];
    cellStart.resize(numCells + 1);
    counts.resize((size_t) numThreads * numCells);
    // each thread's beads (a contiguous share, in order) counted per cell; the bodies' motion
    threads.execute([&](ThreadPool&, int t) {
        int* mine = &counts[(size_t) t * numCells];
        fill(mine, mine + numCells, 0);
        int begin, end;
        chunk(t, numThreads, numBeads, begin, end);
        double bx, by, bz, up;
        for (int n = begin; n < end; n++) {
            int cell = fold(x[beads[n]], g, bx, by, bz, up);
            cellOf[n] = cell;
            mine[cell]++;
        }
        chunk(t, numThreads, (int) frames.size(), begin, end);
        bodyMotion(x, v, box, begin, end);
    });
    threads.waitForThreads();
    // a stable counting sort: cell by cell, thread 0's beads first, so in bead order
    int running = 0;
    for (int c = 0; c < numCells; c++) {
        cellStart[c] = running;
        for (int t = 0; t < numThreads; t++) {
            int k = counts[(size_t) t * numCells + c];
            counts[(size_t) t * numCells + c] = running;
            running += k;
        }
    }
    cellStart[numCells] = running;
    threads.execute([&](ThreadPool&, int t) {
        int* next = &counts[(size_t) t * numCells];
        int begin, end;
        chunk(t, numThreads, numBeads, begin, end);
        for (int n = begin; n < end; n++)
            order[next[cellOf[n]]++] = n;
    });
    threads.waitForThreads();
    // the beads' data in cell order, folded into the box (with the fold's image velocity)
    threads.execute([&](ThreadPool&, int t) {
        int begin, end;
        chunk(t, numThreads, numBeads, begin, end);
        for (int s = begin; s < end; s++) {
            int i = beads[order[s]];
            double up;
            fold(x[i], g, px[s], py[s], pz[s], up);
            double u[3] = {v[i][0], v[i][1], v[i][2]};
            int site = siteIndex[i];
            if (site >= 0) {  // a site: V + omega x d of its body's frame
                const double* m = &motion[9 * body[i]];
                double d[3] = {x[i][0] - m[0], x[i][1] - m[1], x[i][2] - m[2]};
                image(d, box);
                dpdSiteVelocity(m + 3, m + 6, d, u);
            }
            vx[s] = u[0] + -g.shearVelocity * up;
            vy[s] = u[1];
            vz[s] = u[2];
            typ[s] = type[i];
            bod[s] = body[i];
            nkey[s] = key[i];
            particle[s] = i;
            fx[s] = fy[s] = fz[s] = 0.0;
        }
    });
    threads.waitForThreads();
}

template <bool SHIFTED, bool VIRIAL>
void CpuCalcDPDPairForceKernel::slabPairs(int cx, unsigned long long stepKey, double invSqrtDt) {
    const Geometry& g = geometry;
    const int gx = g.grid[0], gy = g.grid[1], gz = g.grid[2];
    const int numOffsets = (int) offsets.size();
    const int nt = numTypes;
    const double lengths[3] = {g.lx, g.ly, g.lz};
    const int grid[3] = {gx, gy, gz};
    const double invL[3] = {1.0 / g.lx, 1.0 / g.ly, 1.0 / g.lz};
    const double shearVelocity = g.shearVelocity;
    const double rc2Max = rcMax * rcMax;
    const Entry* tab = table.data();
    const double* zx = zigX.data();
    const double* zf = zigF.data();
    const int* start = cellStart.data();
    int first[14], last[14];
    double shiftX[14] = {0}, shiftY[14] = {0}, shiftZ[14] = {0}, imageVx[14] = {0};
    double vir[12] = {0};
    for (int cy = 0; cy < gy; cy++)
        for (int cz = 0; cz < gz; cz++) {
            int c = (cx * gy + cy) * gz + cz;
            int own[3] = {cx, cy, cz};
            for (int k = 0; k < numOffsets; k++) {
                int n[3];
                double shift[3];
                for (int q = 0; q < 3; q++) {
                    n[q] = own[q] + offsets[k][q];
                    shift[q] = 0.0;
                    if (n[q] >= grid[q]) {
                        n[q] -= grid[q];
                        shift[q] = lengths[q];
                    }
                    else if (n[q] < 0) {
                        n[q] += grid[q];
                        shift[q] = -lengths[q];
                    }
                }
                int nc = (n[0] * gy + n[1]) * gz + n[2];
                first[k + 1] = start[nc];
                last[k + 1] = start[nc + 1];
                if (SHIFTED) {
                    double imagesY = shift[1] / g.ly;  // -1, 0 or 1
                    shiftX[k + 1] = shift[0] + imagesY * g.tilt;
                    shiftY[k + 1] = shift[1];
                    shiftZ[k + 1] = shift[2];
                    imageVx[k + 1] = imagesY * shearVelocity;
                }
            }
            for (int si = start[c]; si < start[c + 1]; si++) {
                const double xi = px[si], yi = py[si], zi = pz[si];
                const double uxi = vx[si], uyi = vy[si], uzi = vz[si];
                const int ti = typ[si], bi = bod[si], oi = nkey[si];
                double fxi = 0.0, fyi = 0.0, fzi = 0.0;
                first[0] = si + 1;
                last[0] = start[c + 1];
                for (int k = 0; k <= numOffsets; k++) {
                    const double xs = xi - shiftX[k], ys = yi - shiftY[k], zs = zi - shiftZ[k];
                    const double uxs = uxi - imageVx[k];
                    for (int sj = first[k]; sj < last[k]; sj++) {
                        double d[3] = {xs - px[sj], ys - py[sj], zs - pz[sj]};
                        double up = 0.0;
                        if (!SHIFTED)
                            up = dpdShearedImage(&d[0], &d[1], &d[2], lengths[0], lengths[1], lengths[2], invL[0],
                                                 invL[1], invL[2], g.tilt);
                        double r2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
                        if (r2 >= rc2Max || r2 == 0.0)
                            continue;
                        const Entry& e = tab[ti * nt + typ[sj]];
                        if (r2 >= e.rc2 || (bi >= 0 && bod[sj] == bi))
                            continue;
                        int oj = nkey[sj];
                        double theta = dpdGaussian(stepKey, (dpd_u64) min(oi, oj), (dpd_u64) max(oi, oj), zx, zf);
                        double dvx = SHIFTED ? uxs - vx[sj] : uxi - up * shearVelocity - vx[sj];
                        DPDPair p = dpdPairForce(d[0], d[1], d[2], r2, dvx, uyi - vy[sj], uzi - vz[sj], e.gamma,
                                                 e.sigma, e.a, e.rc, theta, invSqrtDt);
                        double f = dpdPairTotal(p, conservative);
                        double fxj = f * p.ex, fyj = f * p.ey, fzj = f * p.ez;
                        fxi += fxj;
                        fyi += fyj;
                        fzi += fzj;
                        fx[sj] -= fxj;
                        fy[sj] -= fyj;
                        fz[sj] -= fzj;
                        if (VIRIAL) {
                            double wC[6], wDR[6];
                            dpdPairVirial(p, wC, wDR);
                            for (int q = 0; q < 6; q++) {
                                vir[q] += wC[q];
                                vir[6 + q] += wDR[q];
                            }
                        }
                    }
                }
                fx[si] += fxi;
                fy[si] += fyi;
                fz[si] += fzi;
            }
        }
    for (int q = 0; q < 12; q++)
        slabVirial[12 * cx + q] = vir[q];
}

void CpuCalcDPDPairForceKernel::pairs(ThreadPool& threads, const DPDStepValues& values, bool computeVirial) {
    const Geometry& g = geometry;
    int gx = g.grid[0];
    offsets.clear();
    int reach[3];
    for (int q = 0; q < 3; q++)
        reach[q] = g.grid[q] >= 3 ? 1 : 0;
    for (int ox = -reach[0]; ox <= reach[0]; ox++)
        for (int oy = -reach[1]; oy <= reach[1]; oy++)
            for (int oz = -reach[2]; oz <= reach[2]; oz++)
                if (ox > 0 || (ox == 0 && (oy > 0 || (oy == 0 && oz > 0))))
                    offsets.push_back({ox, oy, oz});
    vector<double> sigma = sigmaTable(gamma, values.kT, values.noisy());
    for (size_t t = 0; t < table.size(); t++)
        table[t].sigma = sigma[t];
    unsigned long long stepKey = dpdStepKey((dpd_u64) values.seed, (dpd_u64) values.step);
    double invSqrtDt = values.invSqrtDt();
    slabVirial.assign(12 * gx, 0.0);
    // slab k writes slabs k and k + 1: even slabs, then odd, then (for an odd count) the last
    int numColours = gx == 1 ? 1 : (gx % 2 == 0 ? 2 : 3);
    for (int colour = 0; colour < numColours; colour++) {
        vector<int> mine;
        for (int s = 0; s < gx; s++) {
            int of = gx == 1 ? 0 : (numColours == 3 && s == gx - 1 ? 2 : s % 2);
            if (of == colour)
                mine.push_back(s);
        }
        atomic<int> next(0);
        threads.execute([&](ThreadPool&, int) {
            for (int k = next++; k < (int) mine.size(); k = next++) {
                int s = mine[k];
                if (g.shifted)
                    computeVirial ? slabPairs<true, true>(s, stepKey, invSqrtDt)
                                  : slabPairs<true, false>(s, stepKey, invSqrtDt);
                else
                    computeVirial ? slabPairs<false, true>(s, stepKey, invSqrtDt)
                                  : slabPairs<false, false>(s, stepKey, invSqrtDt);
            }
        });
        threads.waitForThreads();
    }
    for (int s = 0; s < gx; s++)
        for (int q = 0; q < 12; q++)
            lastVirial[q] += slabVirial[12 * s + q];
}

double CpuCalcDPDPairForceKernel::execute(ContextImpl& context, const DPDPairForce& force, bool includeForces,
                                          bool includeEnergy) {
    ReferencePlatform::PlatformData& data = *reinterpret_cast<ReferencePlatform::PlatformData*>(context.getPlatformData());
    ThreadPool& threads = CpuPlatform::getPlatformData(context).threads;
    int numThreads = threads.getNumThreads();
    const vector<Vec3>& positions = *data.positions;
    vector<Vec3>& contextForces = *data.forces;
    int numParticles = (int) positions.size();
    int numBeads = (int) beads.size();
    DPDStepValues values = DPDStepValues::read(context, force);
    Vec3 boxA, boxB, boxC;
    context.getPeriodicBoxVectors(boxA, boxB, boxC);
    auto addForces = [&]() {
        threads.execute([&](ThreadPool&, int t) {
            int begin, end;
            chunk(t, numThreads, numBeads, begin, end);
            for (int s = begin; s < end; s++)
                contextForces[particle[s]] += Vec3(fx[s], fy[s], fz[s]);
        });
        threads.waitForThreads();
    };
    if (hasLast && values.same(lastValues) && boxA == lastBox[0] && boxB == lastBox[1] && boxC == lastBox[2]) {
        atomic<bool> same(true);
        threads.execute([&](ThreadPool&, int t) {
            int begin, end;
            chunk(t, numThreads, numParticles, begin, end);
            if (!equal(positions.begin() + begin, positions.begin() + end, lastPositions.begin() + begin))
                same = false;
        });
        threads.waitForThreads();
        if (same) {
            // a query between steps: the forces of the step itself, not those at other velocities
            addForces();
            return 0.0;
        }
    }
    if (!frames.empty())
        context.computeVirtualSites();  // OpenMM's CustomIntegrator places sites only at the step's end
    DPDBox box = DPDBox::of(boxA, boxB, boxC);
    if (box.lx < 2 * rcMax || box.ly < 2 * rcMax || box.lz < 2 * rcMax)
        throw OpenMMException("the DPD pair force needs a periodic box at least twice its largest cutoff along each axis");
    hasLast = false;
    lastVirial.fill(0.0);
    // cells of the fractional coordinates (a leaning box's cells are parallelograms), at
    // least r_c across: the width of the lattice planes across x is L_x L_y / |b|
    Geometry& g = geometry;
    g.lx = box.lx;
    g.ly = box.ly;
    g.lz = box.lz;
    g.tilt = box.tilt;
    g.shearVelocity = values.shearRate * box.ly;
    double widths[3] = {box.lx * (box.ly / std::hypot(box.ly, box.tilt)), box.ly, box.lz};
    g.shifted = true;
    for (int q = 0; q < 3; q++) {
        g.grid[q] = (int) std::floor(widths[q] / rcMax);
        if (g.grid[q] < 3) {
            g.grid[q] = 1;  // searched as one layer: the pair's minimum image does the rest
            g.shifted = false;
        }
    }
    const vector<Vec3>& velocities = *data.velocities;
    bin(threads, positions, velocities, box);
    if (thermostat || conservative)
        pairs(threads, values, force.getComputeVirial());
    // a non-finite pair force leaves its beads' sums non-finite (NaN and inf propagate)
    atomic<bool> finite(true);
    threads.execute([&](ThreadPool&, int t) {
        int begin, end;
        chunk(t, numThreads, numBeads, begin, end);
        for (int s = begin; s < end; s++)
            if (!(std::isfinite(fx[s]) && std::isfinite(fy[s]) && std::isfinite(fz[s]))) {
                finite = false;
                break;
            }
    });
    threads.waitForThreads();
    if (!finite)
        throw notFinite(values.step);
    lastPositions.resize(numParticles);
    threads.execute([&](ThreadPool&, int t) {
        int begin, end;
        chunk(t, numThreads, numBeads, begin, end);
        for (int s = begin; s < end; s++)
            contextForces[particle[s]] += Vec3(fx[s], fy[s], fz[s]);
        chunk(t, numThreads, numParticles, begin, end);
        copy(positions.begin() + begin, positions.begin() + end, lastPositions.begin() + begin);
    });
    threads.waitForThreads();
    hasLast = true;
    lastValues = values;
    lastBox = {boxA, boxB, boxC};
    return 0.0;
}

bool CpuCalcDPDPairForceKernel::getLast(ContextImpl& context, long long& step, double* virial, vector<Vec3>* forces) {
    if (!hasLast)
        return false;
    step = lastValues.step;
    for (int q = 0; q < 12; q++)
        virial[q] = lastVirial[q];
    if (forces != nullptr) {
        forces->assign(key.size(), Vec3());
        for (size_t s = 0; s < beads.size(); s++)
            (*forces)[particle[s]] = Vec3(fx[s], fy[s], fz[s]);
    }
    return true;
}
