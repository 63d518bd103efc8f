#ifndef OPENMM_DPD_CPU_KERNELS_H_
#define OPENMM_DPD_CPU_KERNELS_H_

/*
 * The CPU-platform kernel of DPDPairForce: the physics of the Reference kernel (forces,
 * virial, noise, rigid sites, Lees–Edwards shear, NaN check, the between-step cache) on the
 * CPU platform's own ThreadPool (its Threads property), the same forces bit for bit whatever
 * the thread count, and the same as the numba kernel's (openmm_dpd/_kernels.py) wherever the
 * beads' velocities are the same (everywhere but rigid sites, whose V + omega x d is rounded
 * as the Reference kernel rounds it).
 *
 * One evaluation is one parallel region of the pool, its phases separated by barriers:
 *  1. each thread's share of the beads (in particle order, read sequentially) folded into the
 *     box by the lattice and written as one 64-byte record each; counted per cell;
 *  2. a stable counting sort into cells (so a cell's beads keep particle order);
 *  3. the records gathered into arrays in cell order, one per component (one cache line read
 *     per bead);
 *  4. the pairs, half-shell over x-slabs of cells, coloured so that no two slabs running at once
 *     write the same beads (slab k writes slabs k and k + 1): even slabs, then odd, then (for an
 *     odd count) the last; a thread takes the next slab of the colour.  A neighbour cell across
 *     a periodic face is searched with its image shift (no minimum image per pair), and z
 *     neighbours of equal shift are one run of slots.  Per cell: the candidates within the
 *     largest cutoff are kept branch-free, then their noise, their forces (dpd_pair.h) and
 *     the sums, in the visit order of the numba kernel.  Every bead's sum thus has one order
 *     whatever thread runs which slab;
 *  5. the sums checked for NaN/inf, then added to the Context's forces through the inverse of
 *     the sort (sequential writes).
 * The cells are rebuilt every evaluation, not kept as a Verlet list with a skin: in the
 * standard fluid (kT = 1, dt = 0.04, N = 24000) the fastest bead moves 0.20 r_c in one step,
 * beyond half of LAMMPS's DPD skin (0.3 r_c), so such a list would be rebuilt every step; a
 * skin wide enough to last three steps (1.1 r_c) would hold ~9x the pairs in range.  The pair
 * order must also stay the numba kernel's, which a list kept across steps would not keep.
 * Every buffer is kept between calls.  Phases 1, 3 and 4 are compiled for the baseline and,
 * on x86-64 with GCC, for AVX2 and AVX-512 (CpuDPDWalk.h, with explicit SIMD candidate
 * scans); all compute the same numbers, and a Context takes the CPU's best unless the
 * environment's OPENMM_DPD_CPU_SIMD=baseline|avx2 caps it (for comparisons).
 */

#include "openmm_dpd/DPDKernels.h"
#include "openmm/KernelFactory.h"
#include "openmm/internal/ThreadPool.h"
#include <array>
#include <atomic>
#include <vector>

namespace OpenMMDPD {

class CpuCalcDPDPairForceKernel : public CalcDPDPairForceKernel, private DPDTables {
public:
    CpuCalcDPDPairForceKernel(std::string name, const OpenMM::Platform& platform)
        : CalcDPDPairForceKernel(name, platform) {}
    void initialize(const OpenMM::System& system, const DPDPairForce& force) override;
    double execute(OpenMM::ContextImpl& context, const DPDPairForce& force, bool includeForces, bool includeEnergy) override;
    double executeConservative(OpenMM::ContextImpl& context, const DPDPairForce& force, int forceSign) override;
    void copyParametersToContext(OpenMM::ContextImpl& context, const DPDPairForce& force) override;
    bool getLast(OpenMM::ContextImpl& context, long long& step, double* virial, std::vector<OpenMM::Vec3>* forces) override;
    bool hasStepAcceleration(OpenMM::ContextImpl& context) override;
    void setStepAcceleration(OpenMM::ContextImpl& context, const std::vector<OpenMM::Vec3>& acceleration) override;
    /* The drift and kick of the Reference kernel, each thread on its share of the particles. */
    void drift(OpenMM::ContextImpl& context, const DPDStepValues& values) override;
    void kick(OpenMM::ContextImpl& context, const DPDStepValues& values) override;
    void markStepEnd(OpenMM::ContextImpl& context) override;
    bool leftAsStepEnded(OpenMM::ContextImpl& context) override;

    /* The box, its cells and the constants of one evaluation. */
    struct Geometry {
        double lx, ly, lz, tilt, shearVelocity;
        int grid[3];
        bool shifted;  // every dimension has >= 3 cells: neighbours by image shifts
        unsigned long long stepKey;
        double invSqrtDt;
    };
    /* One bead of an evaluation: folded position, velocity (with the fold's image velocity). */
    struct alignas(64) Bead {
        double x, y, z, vx, vy, vz;
        int type, body, key, pad;
    };
    /* A run of neighbour slots and its image: shift (sx, sy, sz), x velocity vx. */
    struct Range {
        int first, last;
        double sx, sy, sz, vx;
    };
    /* One pair-table entry. */
    struct Entry {
        double gamma, sigma, a, rc, rc2;
    };

    /* What one pass over the pairs computes: the thermostat's terms too (else the conservative
       alone), the virial, the conservative energy; whether it is the step's evaluation (its
       forces by atom and positions kept as the last evaluation's); the sign its forces are
       added to the Context's with. */
    struct Pass {
        bool thermostatTerms, virial, energy, keep;
        double forceSign = 1.0;
    };

private:
    class Barrier;
    double run(OpenMM::ThreadPool& threads, const std::vector<OpenMM::Vec3>& x, const std::vector<OpenMM::Vec3>& v,
               std::vector<OpenMM::Vec3>* contextForces, const DPDBox& box, const DPDStepValues& values, const Pass& pass);
    void bodyMotion(const std::vector<OpenMM::Vec3>& x, const std::vector<OpenMM::Vec3>& v, const DPDBox& box);
    void evaluate(int thread, int numThreads, const std::vector<OpenMM::Vec3>& x, const std::vector<OpenMM::Vec3>& v,
                  std::vector<OpenMM::Vec3>* contextForces, const DPDBox& box, const Pass& pass, Barrier& barrier);
    void slabPairs(int slab, const Pass& pass);

    // of the force: the beads (particles that take part), per particle its type, body, noise
    // key and site index (-1: not a site); the frames (4 members, -1 for a 3-particle frame)
    std::vector<int> beads, type, body, key, siteIndex;
    std::vector<std::array<int, 4> > frames;
    std::vector<Entry> table, conservativeTable;  // conservativeTable: gamma = sigma = 0
    DPDExclusionTable keyExclusions;  // the exclusions by pair key, the walk's bead label
    double rcMax = 0;
    int simd = 0;  // the pair walk's instruction set: 0 baseline, 1 AVX2, 2 AVX-512
    // of one evaluation, kept between calls
    Geometry geometry{};
    std::vector<std::array<int, 3> > offsets;  // the half shell: neighbour cells after (0, 0, 0)
    std::vector<std::vector<int> > colours;    // the slabs of each colour
    std::atomic<int> nextSlab[3];
    std::vector<Bead> records;                 // by bead
    std::vector<int> cellOf, slotOf;           // by bead
    std::vector<int> cellStart, counts, order; // order: slot -> bead
    std::vector<double> px, py, pz, vx, vy, vz, forces, motion;  // by slot; motion: per body
    std::vector<double> slabSums;  // per slab: its virial (12), then its conservative energy
    std::vector<int> typ, bod, nkey;           // by slot
    std::atomic<bool> finite;
    // the last evaluation (the step's): its key (parameters, positions, box, the velocities it
    // answers at), virial and forces by atom
    DPDLastEvaluation last;
    std::vector<double> masses;
    DPDStepAcceleration stepAcceleration;
    std::vector<OpenMM::Vec3> predicted;  // the predictor velocities
    std::vector<OpenMM::Vec3> lastPositions, lastVelocities, lastForce;
    DPDStepEnd stepEnd;
    std::array<double, 12> lastVirial{};
};

class CpuDPDKernelFactory : public OpenMM::KernelFactory {
public:
    OpenMM::KernelImpl* createKernelImpl(std::string name, const OpenMM::Platform& platform, OpenMM::ContextImpl& context) const override;
};

/* Registers the CPU kernel if `platform` is OpenMM's CPU platform; returns whether it did. */
bool registerCpuDPDKernels(OpenMM::Platform& platform);

} // namespace OpenMMDPD

#endif
