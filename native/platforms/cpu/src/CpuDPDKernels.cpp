/* CPU-platform kernel of DPDPairForce: see CpuDPDKernels.h. */

#include "CpuDPDKernels.h"
#include "openmm/OpenMMException.h"
#include "openmm/reference/ReferencePlatform.h"
#include "CpuPlatform.h"
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <thread>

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
 * shifts x by the tilt), and its cell of the fractional coordinates; imagesY: how many box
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

/*
 * The threads of one parallel region wait here for each other: a short spin (the phases
 * are short), then yielding, so that a machine with fewer free cores than threads still
 * moves on.
 */
class CpuCalcDPDPairForceKernel::Barrier {
public:
    explicit Barrier(int count) : count(count) {}
    void wait() {
        int generation = passed.load(memory_order_acquire);
        if (arrived.fetch_add(1, memory_order_acq_rel) == count - 1) {
            arrived.store(0, memory_order_relaxed);
            passed.store(generation + 1, memory_order_release);
            return;
        }
        for (int spins = 0; passed.load(memory_order_acquire) == generation; spins++) {
            if (spins < 4000) {
#if defined(__x86_64__) || defined(__i386__)
                __builtin_ia32_pause();
#endif
            }
            else
                this_thread::yield();
        }
    }

private:
    const int count;
    atomic<int> arrived{0}, passed{0};
};

void CpuCalcDPDPairForceKernel::initialize(const System& system, const DPDPairForce& force) {
    type = force.getTypes();
    body = force.getBodies();
    key = force.getPairKeys();
    read(force);
    rcMax = force.getMaxCutoff();
    for (const vector<int>& frame : force.getBodyFrames())
        frames.push_back({frame[0], frame[1], frame[2], frame.size() == 4 ? frame[3] : -1});
    siteIndex.assign(key.size(), -1);
    int numSites = 0;
    for (int i = 0; i < (int) key.size(); i++) {
        if (key[i] >= 0)
            beads.push_back(i);
        if (body[i] >= 0) {
            if (body[i] >= (int) frames.size())
                throw OpenMMException("DPDPairForce: a site names a body without a frame");
            siteIndex[i] = numSites++;
        }
    }
    for (size_t t = 0; t < gamma.size(); t++)
        table.push_back(Entry{gamma[t], 0.0, a[t], rCut[t], rCut[t] * rCut[t]});
    motion.assign(9 * frames.size(), 0.0);
    size_t numBeads = beads.size();
    records.resize(numBeads);
    for (vector<double>* array : {&px, &py, &pz, &vx, &vy, &vz})
        array->assign(numBeads, 0.0);
    forces.assign(3 * numBeads, 0.0);
    for (vector<int>* array : {&cellOf, &slotOf, &order, &typ, &bod, &nkey})
        array->assign(numBeads, 0);
}

/* Each body's centre, V and omega of its frame (dpd_rigid.h), as the Reference kernel has them. */
void CpuCalcDPDPairForceKernel::bodyMotion(const vector<Vec3>& x, const vector<Vec3>& v, const DPDBox& box) {
    for (size_t b = 0; b < frames.size(); b++) {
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

template <bool SHIFTED, bool VIRIAL>
void CpuCalcDPDPairForceKernel::slabPairs(int cx) {
    const Geometry& g = geometry;
    const int gy = g.grid[1], gz = g.grid[2];
    const int grid[3] = {g.grid[0], gy, gz};
    const double lengths[3] = {g.lx, g.ly, g.lz};
    const double invL[3] = {1.0 / g.lx, 1.0 / g.ly, 1.0 / g.lz};
    const double tilt = g.tilt, shearVelocity = g.shearVelocity, invSqrtDt = g.invSqrtDt;
    const unsigned long long stepKey = g.stepKey;
    const double rc2Max = rcMax * rcMax;
    const int nt = numTypes;
    const bool fused = conservative;
    const int numOffsets = (int) offsets.size();
    const Entry* __restrict tab = table.data();
    const double* zx = zigX.data();
    const double* zf = zigF.data();
    const int* __restrict start = cellStart.data();
    const double* __restrict X = px.data();
    const double* __restrict Y = py.data();
    const double* __restrict Z = pz.data();
    const double* __restrict VX = vx.data();
    const double* __restrict VY = vy.data();
    const double* __restrict VZ = vz.data();
    const int* __restrict T = typ.data();
    const int* __restrict B = bod.data();
    const int* __restrict K = nkey.data();
    double* __restrict F = forces.data();
    // the neighbour cells of one cell as runs of slots, each with its image shift (across y:
    // the box vector b, whose image moves with shearVelocity in x); consecutive cells of
    // equal shift (z neighbours) are one run, so the beads are visited in the same order
    Range ranges[16];
    // a batch of candidates (slot j, owner i << 4 | run), then of the pairs in range
    const int capacity = 512;
    int candidate[capacity], tag[capacity];
    int pj[capacity], pi[capacity];
    double dx[capacity], dy[capacity], dz[capacity], r2s[capacity], dvx[capacity], dvy[capacity], dvz[capacity];
    double pg[capacity], ps[capacity], pa[capacity], prc[capacity], theta[capacity];
    double fxs[capacity], fys[capacity], fzs[capacity];
    double ex[VIRIAL ? capacity : 1], ey[VIRIAL ? capacity : 1], ez[VIRIAL ? capacity : 1], rs[VIRIAL ? capacity : 1],
        fc[VIRIAL ? capacity : 1], fdr[VIRIAL ? capacity : 1];
    double vir[12] = {0};
    int current = -1;  // the bead whose sum is open, and its sum
    double fxi = 0.0, fyi = 0.0, fzi = 0.0;
    auto commit = [&]() {
        if (current >= 0) {
            F[3 * current] += fxi;
            F[3 * current + 1] += fyi;
            F[3 * current + 2] += fzi;
        }
    };
    // the pairs of the batch's candidates, in visit order
    auto flush = [&](int count) {
        int n = 0;
        for (int m = 0; m < count; m++) {
            const int sj = candidate[m], si = tag[m] >> 4;
            const Range& r = ranges[tag[m] & 15];
            double d[3] = {(X[si] - r.sx) - X[sj], (Y[si] - r.sy) - Y[sj], (Z[si] - r.sz) - Z[sj]};
            double up = 0.0;
            if (!SHIFTED)
                up = dpdShearedImage(&d[0], &d[1], &d[2], lengths[0], lengths[1], lengths[2], invL[0], invL[1],
                                     invL[2], tilt);
            const double r2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
            const Entry& e = tab[T[si] * nt + T[sj]];
            const int bi = B[si];
            pj[n] = sj;
            pi[n] = si;
            dx[n] = d[0];
            dy[n] = d[1];
            dz[n] = d[2];
            r2s[n] = r2;
            dvx[n] = SHIFTED ? (VX[si] - r.vx) - VX[sj] : VX[si] - up * shearVelocity - VX[sj];
            dvy[n] = VY[si] - VY[sj];
            dvz[n] = VZ[si] - VZ[sj];
            pg[n] = e.gamma;
            ps[n] = e.sigma;
            pa[n] = e.a;
            prc[n] = e.rc;
            n += (r2 < e.rc2) & !(bi >= 0 && B[sj] == bi);
        }
        for (int m = 0; m < n; m++) {
            const int oi = K[pi[m]], oj = K[pj[m]];
            theta[m] = dpdGaussian(stepKey, (dpd_u64) min(oi, oj), (dpd_u64) max(oi, oj), zx, zf);
        }
        for (int m = 0; m < n; m++) {
            const DPDPair p = dpdPairForce(dx[m], dy[m], dz[m], r2s[m], dvx[m], dvy[m], dvz[m], pg[m], ps[m], pa[m],
                                           prc[m], theta[m], invSqrtDt);
            const double f = dpdPairTotal(p, fused);
            fxs[m] = f * p.ex;
            fys[m] = f * p.ey;
            fzs[m] = f * p.ez;
            if (VIRIAL) {
                ex[m] = p.ex;
                ey[m] = p.ey;
                ez[m] = p.ez;
                rs[m] = p.r;
                fc[m] = p.fC;
                fdr[m] = p.fDR;
            }
        }
        for (int m = 0; m < n; m++) {
            if (pi[m] != current) {
                commit();
                current = pi[m];
                fxi = fyi = fzi = 0.0;
            }
            fxi += fxs[m];
            fyi += fys[m];
            fzi += fzs[m];
            double* fj = &F[3 * pj[m]];
            fj[0] -= fxs[m];
            fj[1] -= fys[m];
            fj[2] -= fzs[m];
            if (VIRIAL) {
                DPDPair p;
                p.ex = ex[m];
                p.ey = ey[m];
                p.ez = ez[m];
                p.r = rs[m];
                p.fC = fc[m];
                p.fDR = fdr[m];
                double wC[6], wDR[6];
                dpdPairVirial(p, wC, wDR);
                for (int q = 0; q < 6; q++) {
                    vir[q] += wC[q];
                    vir[6 + q] += wDR[q];
                }
            }
        }
    };
    for (int cy = 0; cy < gy; cy++)
        for (int cz = 0; cz < gz; cz++) {
            const int c = (cx * gy + cy) * gz + cz;
            const int own[3] = {cx, cy, cz};
            int numRanges = 1;
            ranges[0] = Range{start[c], start[c + 1], 0.0, 0.0, 0.0, 0.0};  // the cell, from the bead after i on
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
                const int nc = (n[0] * gy + n[1]) * gz + n[2];
                Range r{start[nc], start[nc + 1], 0.0, 0.0, 0.0, 0.0};
                if (SHIFTED) {
                    double imagesY = shift[1] / g.ly;  // -1, 0 or 1
                    r.sx = shift[0] + imagesY * tilt;
                    r.sy = shift[1];
                    r.sz = shift[2];
                    r.vx = imagesY * shearVelocity;
                }
                Range& previous = ranges[numRanges - 1];
                if (r.first == previous.last && r.sx == previous.sx && r.sy == previous.sy && r.sz == previous.sz &&
                    r.vx == previous.vx)
                    previous.last = r.last;
                else if (r.first < r.last)
                    ranges[numRanges++] = r;
            }
            int count = 0;
            for (int si = start[c]; si < start[c + 1]; si++) {
                const double xi = X[si], yi = Y[si], zi = Z[si];
                ranges[0].first = si + 1;
                for (int k = 0; k < numRanges; k++) {
                    const Range& r = ranges[k];
                    const double xs = xi - r.sx, ys = yi - r.sy, zs = zi - r.sz;
                    const int label = si << 4 | k;
                    for (int lo = r.first; lo < r.last; lo += capacity) {
                        const int hi = min(r.last, lo + capacity);
                        if (count + (hi - lo) > capacity) {
                            flush(count);
                            count = 0;
                        }
                        for (int sj = lo; sj < hi; sj++) {
                            double d[3] = {xs - X[sj], ys - Y[sj], zs - Z[sj]};
                            if (!SHIFTED)
                                dpdShearedImage(&d[0], &d[1], &d[2], lengths[0], lengths[1], lengths[2], invL[0],
                                                invL[1], invL[2], tilt);
                            const double r2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
                            candidate[count] = sj;
                            tag[count] = label;
                            count += (r2 < rc2Max) & (r2 != 0.0);
                        }
                    }
                }
            }
            flush(count);
        }
    commit();
    for (int q = 0; q < 12; q++)
        slabVirial[12 * cx + q] = vir[q];
}

void CpuCalcDPDPairForceKernel::evaluate(int t, int numThreads, const vector<Vec3>& x, const vector<Vec3>& v,
                                         vector<Vec3>& contextForces, const DPDBox& box, bool computeVirial,
                                         Barrier& barrier) {
    const Geometry& g = geometry;
    const int numBeads = (int) beads.size();
    const int numCells = g.grid[0] * g.grid[1] * g.grid[2];
    int begin, end;
    chunk(t, numThreads, numBeads, begin, end);
    // 1. this thread's beads folded into the box and counted per cell
    int* next = &counts[(size_t) t * numCells];
    fill(next, next + numCells, 0);
    for (int n = begin; n < end; n++) {
        const int i = beads[n];
        Bead& b = records[n];
        double up;
        int cell = fold(x[i], g, b.x, b.y, b.z, up);
        double u[3] = {v[i][0], v[i][1], v[i][2]};
        if (siteIndex[i] >= 0) {  // a site: V + omega x d of its body's frame
            const double* m = &motion[9 * body[i]];
            double d[3] = {x[i][0] - m[0], x[i][1] - m[1], x[i][2] - m[2]};
            image(d, box);
            dpdSiteVelocity(m + 3, m + 6, d, u);
        }
        b.vx = u[0] + -g.shearVelocity * up;
        b.vy = u[1];
        b.vz = u[2];
        b.type = type[i];
        b.body = body[i];
        b.key = key[i];
        cellOf[n] = cell;
        next[cell]++;
    }
    barrier.wait();
    // 2. a stable counting sort: cell by cell, thread 0's beads first, so in bead order
    if (t == 0) {
        int running = 0;
        for (int c = 0; c < numCells; c++) {
            cellStart[c] = running;
            for (int s = 0; s < numThreads; s++) {
                int k = counts[(size_t) s * numCells + c];
                counts[(size_t) s * numCells + c] = running;
                running += k;
            }
        }
        cellStart[numCells] = running;
    }
    barrier.wait();
    for (int n = begin; n < end; n++) {
        int s = next[cellOf[n]]++;
        order[s] = n;
        slotOf[n] = s;
    }
    barrier.wait();
    // 3. the beads in cell order, one array per component
    for (int s = begin; s < end; s++) {
        const Bead& b = records[order[s]];
        px[s] = b.x;
        py[s] = b.y;
        pz[s] = b.z;
        vx[s] = b.vx;
        vy[s] = b.vy;
        vz[s] = b.vz;
        typ[s] = b.type;
        bod[s] = b.body;
        nkey[s] = b.key;
        forces[3 * s] = forces[3 * s + 1] = forces[3 * s + 2] = 0.0;
    }
    barrier.wait();
    // 4. the pairs, colour by colour
    if (thermostat || conservative)
        for (size_t colour = 0; colour < colours.size(); colour++) {
            const vector<int>& mine = colours[colour];
            for (int k = nextSlab[colour]++; k < (int) mine.size(); k = nextSlab[colour]++) {
                if (g.shifted)
                    computeVirial ? slabPairs<true, true>(mine[k]) : slabPairs<true, false>(mine[k]);
                else
                    computeVirial ? slabPairs<false, true>(mine[k]) : slabPairs<false, false>(mine[k]);
            }
            barrier.wait();
        }
    // 5. a non-finite pair force leaves its beads' sums non-finite (NaN and inf propagate)
    for (int s = 3 * begin; s < 3 * end; s++)
        if (!std::isfinite(forces[s])) {
            finite = false;
            break;
        }
    barrier.wait();
    if (!finite)
        return;
    for (int n = begin; n < end; n++) {
        const double* f = &forces[3 * slotOf[n]];
        contextForces[beads[n]] += Vec3(f[0], f[1], f[2]);
    }
    int numParticles = (int) x.size();
    chunk(t, numThreads, numParticles, begin, end);
    copy(x.begin() + begin, x.begin() + end, lastPositions.begin() + begin);
}

double CpuCalcDPDPairForceKernel::execute(ContextImpl& context, const DPDPairForce& force, bool includeForces,
                                          bool includeEnergy) {
    ReferencePlatform::PlatformData& data = *reinterpret_cast<ReferencePlatform::PlatformData*>(context.getPlatformData());
    ThreadPool& threads = CpuPlatform::getPlatformData(context).threads;
    const int numThreads = threads.getNumThreads();
    const vector<Vec3>& positions = *data.positions;
    const vector<Vec3>& velocities = *data.velocities;
    vector<Vec3>& contextForces = *data.forces;
    const int numParticles = (int) positions.size();
    const int numBeads = (int) beads.size();
    DPDStepValues values = DPDStepValues::read(context, force);
    Vec3 boxA, boxB, boxC;
    context.getPeriodicBoxVectors(boxA, boxB, boxC);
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
            threads.execute([&](ThreadPool&, int t) {
                int begin, end;
                chunk(t, numThreads, numBeads, begin, end);
                for (int n = begin; n < end; n++) {
                    const double* f = &forces[3 * slotOf[n]];
                    contextForces[beads[n]] += Vec3(f[0], f[1], f[2]);
                }
            });
            threads.waitForThreads();
            return 0.0;
        }
    }
    if (!frames.empty())
        context.computeVirtualSites();  // OpenMM's CustomIntegrator places sites only at the step's end
    DPDBox box = DPDBox::of(boxA, boxB, boxC);
    if (box.lx < 2 * rcMax || box.ly < 2 * rcMax || box.lz < 2 * rcMax)
        throw OpenMMException("the DPD pair force needs a periodic box at least twice its largest cutoff along each axis");
    hasLast = false;
    // cells of the fractional coordinates (a leaning box's cells are parallelograms), at
    // least r_c across: the width of the lattice planes across x is L_x L_y / |b|
    Geometry& g = geometry;
    g.lx = box.lx;
    g.ly = box.ly;
    g.lz = box.lz;
    g.tilt = box.tilt;
    g.shearVelocity = values.shearRate * box.ly;
    g.stepKey = dpdStepKey((dpd_u64) values.seed, (dpd_u64) values.step);
    g.invSqrtDt = values.invSqrtDt();
    double widths[3] = {box.lx * (box.ly / std::hypot(box.ly, box.tilt)), box.ly, box.lz};
    g.shifted = true;
    for (int q = 0; q < 3; q++) {
        g.grid[q] = (int) std::floor(widths[q] / rcMax);
        if (g.grid[q] < 3) {
            g.grid[q] = 1;  // searched as one layer: the pair's minimum image does the rest
            g.shifted = false;
        }
    }
    const int gx = g.grid[0];
    const int numCells = gx * g.grid[1] * g.grid[2];
    cellStart.resize(numCells + 1);
    counts.resize((size_t) numThreads * numCells);
    lastPositions.resize(numParticles);
    offsets.clear();
    int reach[3];
    for (int q = 0; q < 3; q++)
        reach[q] = g.grid[q] >= 3 ? 1 : 0;
    for (int ox = -reach[0]; ox <= reach[0]; ox++)
        for (int oy = -reach[1]; oy <= reach[1]; oy++)
            for (int oz = -reach[2]; oz <= reach[2]; oz++)
                if (ox > 0 || (ox == 0 && (oy > 0 || (oy == 0 && oz > 0))))
                    offsets.push_back({ox, oy, oz});
    // slab k writes slabs k and k + 1: even slabs, then odd, then (for an odd count) the last
    int numColours = gx == 1 ? 1 : (gx % 2 == 0 ? 2 : 3);
    colours.assign(numColours, vector<int>());
    for (int s = 0; s < gx; s++)
        colours[gx == 1 ? 0 : (numColours == 3 && s == gx - 1 ? 2 : s % 2)].push_back(s);
    for (int c = 0; c < 3; c++)
        nextSlab[c] = 0;
    vector<double> sigma = sigmaTable(gamma, values.kT, values.noisy());
    for (size_t k = 0; k < table.size(); k++)
        table[k].sigma = sigma[k];
    slabVirial.assign(12 * gx, 0.0);
    if (!frames.empty())
        bodyMotion(positions, velocities, box);
    finite = true;
    bool computeVirial = force.getComputeVirial();
    Barrier barrier(numThreads);
    threads.execute([&](ThreadPool&, int t) {
        evaluate(t, numThreads, positions, velocities, contextForces, box, computeVirial, barrier);
    });
    threads.waitForThreads();
    if (!finite)
        throw notFinite(values.step);
    lastVirial.fill(0.0);
    for (int s = 0; s < gx; s++)
        for (int q = 0; q < 12; q++)
            lastVirial[q] += slabVirial[12 * s + q];
    hasLast = true;
    lastValues = values;
    lastBox = {boxA, boxB, boxC};
    return 0.0;
}

bool CpuCalcDPDPairForceKernel::getLast(ContextImpl& context, long long& step, double* virial, vector<Vec3>* out) {
    if (!hasLast)
        return false;
    step = lastValues.step;
    for (int q = 0; q < 12; q++)
        virial[q] = lastVirial[q];
    if (out != nullptr) {
        out->assign(key.size(), Vec3());
        for (size_t n = 0; n < beads.size(); n++) {
            const double* f = &forces[3 * slotOf[n]];
            (*out)[beads[n]] = Vec3(f[0], f[1], f[2]);
        }
    }
    return true;
}
