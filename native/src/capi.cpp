/*
 * A small C interface for openmm_dpd/_native.py (ctypes): build the force, hand it to a
 * System, read what an evaluation left, and evaluate the noise (for the cross-check test).
 * Objects cross as the C++ pointers that SWIG's `.this` gives.  Errors come back as a
 * non-zero return and a message from dpd_last_error().
 */

#include "openmm_dpd/DPDPairForce.h"
#include "openmm/Context.h"
#include "openmm/System.h"
#include <cmath>
#include <cstdint>
#include <exception>
#include <string>
#include <vector>

#include "dpd_host.h"

#ifndef DPD_OPENMM_VERSION
#define DPD_OPENMM_VERSION "unknown"
#endif

using namespace OpenMM;
using namespace OpenMMDPD;
using namespace std;

static thread_local string lastError;

template <class F>
static int guarded(F body) {
    try {
        body();
        return 0;
    }
    catch (const exception& e) {
        lastError = e.what();
        return 1;
    }
}

extern "C" {

const char* dpd_last_error() { return lastError.c_str(); }

const char* dpd_built_against() { return DPD_OPENMM_VERSION; }

int dpd_force_create(int numParticles, const int* type, const int* body, const int* pairKey, int numTypes,
                     const double* gamma, const double* a, const double* rCut, int conservative, double seed,
                     double kT, const double* zigX, const double* zigF, void** out) {
    return guarded([&]() {
        size_t tables = (size_t) numTypes * numTypes;
        *out = new DPDPairForce(vector<int>(type, type + numParticles), vector<int>(body, body + numParticles),
                                vector<int>(pairKey, pairKey + numParticles), numTypes,
                                vector<double>(gamma, gamma + tables), vector<double>(a, a + tables),
                                vector<double>(rCut, rCut + tables), conservative != 0, seed, kT,
                                vector<double>(zigX, zigX + 129), vector<double>(zigF, zigF + 129));
    });
}

int dpd_force_add_frame(void* force, int size, const int* particles) {
    return guarded([&]() { static_cast<DPDPairForce*>(force)->addBodyFrame(vector<int>(particles, particles + size)); });
}

/* The System takes ownership; returns the force's index in it through *index. */
int dpd_force_add_to_system(void* force, void* system, int* index) {
    return guarded([&]() { *index = static_cast<System*>(system)->addForce(static_cast<DPDPairForce*>(force)); });
}

void dpd_force_delete(void* force) { delete static_cast<DPDPairForce*>(force); }

void dpd_force_set_compute_virial(void* force, int compute) {
    static_cast<DPDPairForce*>(force)->setComputeVirial(compute != 0);
}

/* Lees–Edwards shear with the default rate `rate` (the context parameter dpd_shear_rate). */
int dpd_force_set_shearing(void* force, int shearing, double rate) {
    return guarded([&]() { static_cast<DPDPairForce*>(force)->setShearing(shearing != 0, rate); });
}

/* *found = 0 when the Context has not evaluated the force yet; forces (3 N) may be null. */
int dpd_force_last(void* force, void* context, int* found, long long* step, double* virial, double* forces) {
    return guarded([&]() {
        vector<Vec3> values;
        *found = static_cast<DPDPairForce*>(force)->getLast(*static_cast<Context*>(context), *step, virial,
                                                            forces != nullptr ? &values : nullptr);
        if (*found && forces != nullptr)
            for (size_t i = 0; i < values.size(); i++)
                for (int q = 0; q < 3; q++)
                    forces[3 * i + q] = values[i][q];
    });
}

void dpd_gaussian_many(uint64_t seed, uint64_t step, int n, const long long* i, const long long* j,
                       const double* zigX, const double* zigF, double* out) {
    dpd_u64 stepKey = dpdStepKey(seed, step);
    for (int k = 0; k < n; k++) {
        long long lo = i[k] < j[k] ? i[k] : j[k], hi = i[k] < j[k] ? j[k] : i[k];
        out[k] = dpdGaussian(stepKey, (dpd_u64) lo, (dpd_u64) hi, zigX, zigF);
    }
}
}
