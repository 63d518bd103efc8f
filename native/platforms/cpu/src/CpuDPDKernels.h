#ifndef OPENMM_DPD_CPU_KERNELS_H_
#define OPENMM_DPD_CPU_KERNELS_H_

/*
 * The CPU-platform kernel of DPDPairForce: the physics of the Reference kernel (forces,
 * virial, noise, rigid sites, Lees–Edwards shear, NaN check, the between-step cache) on the
 * CPU platform's own ThreadPool (its Threads property), the same forces bit for bit whatever
 * the thread count.
 *
 * Layout: the beads are binned into cells of their fractional coordinates (a stable counting
 * sort, so a cell's beads keep particle order) and copied, folded into the box, into arrays
 * in cell order, one per component; the pairs are walked half-shell over x-slabs of cells
 * coloured so that no two slabs running at once write the same beads (slab k writes slabs k
 * and k + 1), neighbour cells across a periodic face by their image shift.  Every bead's sum
 * thus has one order, the numba kernel's (openmm_dpd/_kernels.py), whatever thread runs which
 * slab.  Buffers are kept between calls.
 */

#include "openmm_dpd/DPDKernels.h"
#include "openmm/KernelFactory.h"
#include "openmm/internal/ThreadPool.h"
#include <array>
#include <vector>

namespace OpenMMDPD {

class CpuCalcDPDPairForceKernel : public CalcDPDPairForceKernel, private DPDTables {
public:
    CpuCalcDPDPairForceKernel(std::string name, const OpenMM::Platform& platform)
        : CalcDPDPairForceKernel(name, platform) {}
    void initialize(const OpenMM::System& system, const DPDPairForce& force) override;
    double execute(OpenMM::ContextImpl& context, const DPDPairForce& force, bool includeForces, bool includeEnergy) override;
    bool getLast(OpenMM::ContextImpl& context, long long& step, double* virial, std::vector<OpenMM::Vec3>* forces) override;

    /* The cell geometry and the constants of one evaluation. */
    struct Geometry {
        double lx, ly, lz, tilt, shearVelocity;
        int grid[3];
        bool shifted;  // every dimension has >= 3 cells: neighbours by image shifts
    };
    /* One pair-table entry, packed. */
    struct Entry {
        double gamma, sigma, a, rc, rc2;
    };

private:
    void bodyMotion(const std::vector<OpenMM::Vec3>& x, const std::vector<OpenMM::Vec3>& v, const DPDBox& box, int begin,
                    int end);
    void bin(OpenMM::ThreadPool& threads, const std::vector<OpenMM::Vec3>& x, const std::vector<OpenMM::Vec3>& v,
             const DPDBox& box);
    template <bool SHIFTED, bool VIRIAL>
    void slabPairs(int slab, unsigned long long stepKey, double invSqrtDt);
    void pairs(OpenMM::ThreadPool& threads, const DPDStepValues& values, bool computeVirial);
    // of the force: the beads (particles that take part), per particle its type, body, noise
    // key and site index (-1: not a site); the frames (4 members, -1 for a 3-particle frame)
    std::vector<int> beads, type, body, key, siteIndex, sites;
    std::vector<std::array<int, 4> > frames;
    std::vector<Entry> table;
    double rcMax = 0;
    // of one evaluation, kept between calls
    Geometry geometry{};
    std::vector<int> cellOf, cellStart, counts, order;
    std::vector<std::array<int, 3> > offsets;  // the half shell: neighbour cells after (0, 0, 0)
    std::vector<double> px, py, pz, vx, vy, vz, fx, fy, fz, slabVirial, motion;  // motion: per body centre, V, omega
    std::vector<int> typ, bod, nkey, particle;  // by slot (cell order): type, body, noise key, particle
    // the last evaluation: its key (parameters, positions, box), forces (by slot) and virial
    bool hasLast = false;
    DPDStepValues lastValues{};
    std::vector<OpenMM::Vec3> lastPositions;
    std::array<OpenMM::Vec3, 3> lastBox;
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
