/*
 * Device kernels of DPDPairForce (OpenMM common compute: compiled as OpenCL or CUDA).
 * Prepended by the host: the defines (NUM_TYPES, NUM_ATOMS, PADDED_NUM_ATOMS, NUM_BLOCKS,
 * TILE_SIZE, CONSERVATIVE, SHEARING) and the shared sources openmm_dpd/internal/dpd_noise.h,
 * dpd_rigid.h and dpd_pair.h (native/openmmapi/include; the pair maths is shared with the
 * Reference kernel).
 *
 * The pair walk follows OpenMM's neighbour list: the fixed tiles (the diagonal blocks and
 * those holding exclusions of other forces), then the interacting tiles of the list, each
 * pair once; where the list overflowed (it is enlarged for the next step), every block pair.
 * Tiles are dealt to warps statically and forces and virial are summed in 64-bit fixed
 * point, so every evaluation of one state gives the same numbers on a device.  A pair force
 * that is not finite (or too large for the fixed point) is not added: it raises errorFlag,
 * which the host reads after the kernel.
 *
 * What the force keeps between evaluations (its last forces, the positions they belong to)
 * is stored by original atom index, so that OpenMM's reordering of atoms never scrambles it.
 * Sheared boxes: every image is the Lees-Edwards one of dpd_pair.h; OpenMM may have folded a
 * particle into the box by whole box vectors (posCellOffsets, kept on the host: imageY holds
 * their y parts), and the particle's copy at posq, imageY boxes up from where the integrator
 * has it, moves with imageY gammaDot L_y more in x.
 */

#ifdef CONSERVATIVE
#define DPD_CONSERVATIVE 1
#else
#define DPD_CONSERVATIVE 0
#endif
/* the fixed-point buffers hold |F| < 2^31; a pair force beyond 2^30 is a blown-up run */
#define DPD_FORCE_LIMIT ((real) 1073741824)

DEVICE int dpdInternal(int original, GLOBAL const int* RESTRICT internalIndex) {
    return internalIndex[original];
}

/* The Lees-Edwards minimum image of d (dpd_pair.h) in the box of the kernel's arguments. */
DEVICE mixed3 dpdImage(mixed3 d, real4 periodicBoxSize, real4 invPeriodicBoxSize, real4 periodicBoxVecY) {
    real dx = (real) d.x, dy = (real) d.y, dz = (real) d.z;
    dpdShearedImage(&dx, &dy, &dz, periodicBoxSize.x, periodicBoxSize.y, periodicBoxSize.z, invPeriodicBoxSize.x,
                    invPeriodicBoxSize.y, invPeriodicBoxSize.z, periodicBoxVecY.x);
    return make_mixed3(dx, dy, dz);
}

#define DPD_BOX_ARGS real4 periodicBoxSize, real4 invPeriodicBoxSize, real4 periodicBoxVecX, real4 periodicBoxVecY, \
        real4 periodicBoxVecZ

KERNEL void dpdInvertIndex(GLOBAL const int* RESTRICT atomIndex, GLOBAL int* RESTRICT internalIndex) {
    for (int i = GLOBAL_ID; i < NUM_ATOMS; i += GLOBAL_SIZE)
        internalIndex[atomIndex[i]] = i;
}

/* Per body: centre, V and omega = I^-1 L of its frame (3 or 4 equal masses; frames.w < 0 for 3). */
KERNEL void dpdBodyMotion(int numBodies, GLOBAL const int4* RESTRICT frames, GLOBAL const int* RESTRICT internalIndex,
        GLOBAL const real4* RESTRICT posq, GLOBAL const mixed4* RESTRICT velm, GLOBAL mixed4* RESTRICT bodyCentre,
        GLOBAL mixed4* RESTRICT bodyVelocity, GLOBAL mixed4* RESTRICT bodyOmega, DPD_BOX_ARGS) {
    for (int b = GLOBAL_ID; b < numBodies; b += GLOBAL_SIZE) {
        int4 f = frames[b];
        int count = (f.w < 0 ? 3 : 4);
        int members[4] = {f.x, f.y, f.z, f.w};
        mixed3 d[4];
        mixed3 v[4];
        real4 first = posq[dpdInternal(members[0], internalIndex)];
        mixed3 mean = make_mixed3(0, 0, 0);
        mixed3 vmean = make_mixed3(0, 0, 0);
        for (int p = 0; p < count; p++) {
            int atom = dpdInternal(members[p], internalIndex);
            real4 x = posq[atom];
            d[p] = dpdImage(make_mixed3(x.x - first.x, x.y - first.y, x.z - first.z), periodicBoxSize, invPeriodicBoxSize,
                            periodicBoxVecY);
            mixed4 vel = velm[atom];
            v[p] = make_mixed3(vel.x, vel.y, vel.z);
            mean.x += d[p].x; mean.y += d[p].y; mean.z += d[p].z;
            vmean.x += v[p].x; vmean.y += v[p].y; vmean.z += v[p].z;
        }
        mixed scale = (mixed) 1 / count;
        mean.x *= scale; mean.y *= scale; mean.z *= scale;
        vmean.x *= scale; vmean.y *= scale; vmean.z *= scale;
        mixed s[3][3] = {{0, 0, 0}, {0, 0, 0}, {0, 0, 0}};
        mixed3 L = make_mixed3(0, 0, 0);
        for (int p = 0; p < count; p++) {
            mixed dp[3] = {d[p].x - mean.x, d[p].y - mean.y, d[p].z - mean.z};
            mixed u[3] = {v[p].x - vmean.x, v[p].y - vmean.y, v[p].z - vmean.z};
            L.x += dp[1] * u[2] - dp[2] * u[1];
            L.y += dp[2] * u[0] - dp[0] * u[2];
            L.z += dp[0] * u[1] - dp[1] * u[0];
            for (int r = 0; r < 3; r++)
                for (int c = 0; c < 3; c++)
                    s[r][c] += dp[r] * dp[c];
        }
        mixed Lv[3] = {L.x, L.y, L.z};
        mixed w[3];
        dpdAngularVelocity(s, Lv, w);
        bodyCentre[b] = make_mixed4(first.x + mean.x, first.y + mean.y, first.z + mean.z, 0);
        bodyVelocity[b] = make_mixed4(vmean.x, vmean.y, vmean.z, 0);
        bodyOmega[b] = make_mixed4(w[0], w[1], w[2], 0);
    }
}

/* v = V + omega x d for every site (sites.x: the particle, sites.y: its body), by original index. */
KERNEL void dpdSiteVelocities(int numSites, GLOBAL const int2* RESTRICT sites, GLOBAL const int* RESTRICT internalIndex,
        GLOBAL const real4* RESTRICT posq, GLOBAL const mixed4* RESTRICT bodyCentre, GLOBAL const mixed4* RESTRICT bodyVelocity,
        GLOBAL const mixed4* RESTRICT bodyOmega, GLOBAL mixed4* RESTRICT siteVelocity, DPD_BOX_ARGS) {
    for (int k = GLOBAL_ID; k < numSites; k += GLOBAL_SIZE) {
        int2 site = sites[k];
        real4 x = posq[dpdInternal(site.x, internalIndex)];
        mixed4 c = bodyCentre[site.y];
        mixed3 d = dpdImage(make_mixed3(x.x - c.x, x.y - c.y, x.z - c.z), periodicBoxSize, invPeriodicBoxSize, periodicBoxVecY);
        mixed4 V = bodyVelocity[site.y];
        mixed4 w = bodyOmega[site.y];
        siteVelocity[site.x] = make_mixed4(V.x + w.y * d.z - w.z * d.y, V.y + w.z * d.x - w.x * d.z, V.z + w.x * d.y - w.y * d.x, 0);
    }
}

/* One pair: its force on atom1 summed into f1, on atom2 added at once; the virial into vir. */
DEVICE void dpdOnePair(int atom1, int atom2, GLOBAL const real4* RESTRICT posq, GLOBAL const mixed4* RESTRICT velm,
        GLOBAL const int* RESTRICT atomIndex, GLOBAL const int4* RESTRICT info, GLOBAL const mixed4* RESTRICT siteVelocity,
        GLOBAL const real4* RESTRICT table, GLOBAL mm_ulong* RESTRICT pairForce, mm_ulong stepKey, mixed invSqrtDt,
        GLOBAL const dpd_real* RESTRICT zigX, GLOBAL const dpd_real* RESTRICT zigF, int computeVirial, mm_long* f1,
        mm_long* vir, mixed shearVelocity, GLOBAL const int* RESTRICT imageY, GLOBAL int* RESTRICT errorFlag, DPD_BOX_ARGS,
        int thermostatTerms, int computeEnergy, mixed* energy, GLOBAL const int* RESTRICT exclusionStart,
        GLOBAL const int* RESTRICT exclusionPartner) {
    int orig1 = atomIndex[atom1];
    int orig2 = atomIndex[atom2];
    int4 p1 = info[orig1];
    int4 p2 = info[orig2];
    if (p1.z < 0 || p2.z < 0 || (p1.y >= 0 && p1.y == p2.y))
        return;  // an inert particle, or a pair inside one body
    real4 q1 = posq[atom1];
    real4 q2 = posq[atom2];
    real dx = q1.x - q2.x, dy = q1.y - q2.y, dz = q1.z - q2.z;
    real up = dpdShearedImage(&dx, &dy, &dz, periodicBoxSize.x, periodicBoxSize.y, periodicBoxSize.z,
                              invPeriodicBoxSize.x, invPeriodicBoxSize.y, invPeriodicBoxSize.z, periodicBoxVecY.x);
    real r2 = dx * dx + dy * dy + dz * dz;
    real4 t = table[p1.x * NUM_TYPES + p2.x];  // gamma, sigma, a, r_cut
    if (r2 >= t.w * t.w || r2 == 0)
        return;
#ifdef EXCLUSIONS
    for (int k = exclusionStart[orig1]; k < exclusionStart[orig1 + 1]; k++)
        if (exclusionPartner[k] == orig2)
            t.z = 0;  // an excluded pair: no conservative term (DPDPairForce::setExclusions)
#endif
    mixed4 v1 = (p1.y >= 0 ? siteVelocity[orig1] : velm[atom1]);
    mixed4 v2 = (p2.y >= 0 ? siteVelocity[orig2] : velm[atom2]);
#ifdef SHEARING
    // j's image is `up` boxes up from i; OpenMM's folds moved each copy imageY boxes up
    mixed images = (mixed) up - (mixed) imageY[atom1] + (mixed) imageY[atom2];
    mixed dvx = v1.x - images * shearVelocity - v2.x;
#else
    mixed dvx = v1.x - v2.x;
#endif
    mm_ulong lo = (mm_ulong) min(p1.z, p2.z);
    mm_ulong hi = (mm_ulong) max(p1.z, p2.z);
    // thermostatTerms 0: the conservative term alone (DPDPairForce::setConservativeGroup)
    real theta = thermostatTerms ? (real) dpdGaussian(stepKey, lo, hi, zigX, zigF) : (real) 0;
    real gamma = thermostatTerms ? t.x : (real) 0, sigma = thermostatTerms ? t.y : (real) 0;
    DPDPair p = dpdPairForce(dx, dy, dz, r2, (real) dvx, (real) (v1.y - v2.y), (real) (v1.z - v2.z), gamma, sigma, t.z, t.w,
                             theta, (real) invSqrtDt);
    real f = dpdPairTotal(p, DPD_CONSERVATIVE);
    if (!dpdPairFinite(p, f)) {
        errorFlag[0] = 1;
        return;
    }
    if (fabs(p.fC) + fabs(p.fDR) >= DPD_FORCE_LIMIT) {
        errorFlag[0] = 2;
        return;
    }
    real fx = f * p.ex, fy = f * p.ey, fz = f * p.ez;
    f1[0] += realToFixedPoint(fx);
    f1[1] += realToFixedPoint(fy);
    f1[2] += realToFixedPoint(fz);
    ATOMIC_ADD(&pairForce[atom2], (mm_ulong) realToFixedPoint(-fx));
    ATOMIC_ADD(&pairForce[atom2 + PADDED_NUM_ATOMS], (mm_ulong) realToFixedPoint(-fy));
    ATOMIC_ADD(&pairForce[atom2 + 2 * PADDED_NUM_ATOMS], (mm_ulong) realToFixedPoint(-fz));
    if (computeVirial) {
        real wC[6], wDR[6];
        dpdPairVirial(p, wC, wDR);
        for (int q = 0; q < 6; q++) {
            vir[q] += realToFixedPoint(wC[q]);
            vir[6 + q] += realToFixedPoint(wDR[q]);
        }
    }
#ifdef CONSERVATIVE
    if (computeEnergy)
        *energy += (mixed) dpdPairEnergy(p.r, t.z, t.w);
#endif
}

DEVICE void dpdFlush(int atom1, mm_long* f1, GLOBAL mm_ulong* RESTRICT pairForce) {
    if (f1[0] != 0 || f1[1] != 0 || f1[2] != 0) {
        ATOMIC_ADD(&pairForce[atom1], (mm_ulong) f1[0]);
        ATOMIC_ADD(&pairForce[atom1 + PADDED_NUM_ATOMS], (mm_ulong) f1[1]);
        ATOMIC_ADD(&pairForce[atom1 + 2 * PADDED_NUM_ATOMS], (mm_ulong) f1[2]);
    }
    f1[0] = f1[1] = f1[2] = 0;
}

#define DPD_PAIR_ARGS posq, velm, atomIndex, info, siteVelocity, table, pairForce, stepKey, invSqrtDt, zigX, zigF, \
        computeVirial, f1, vir, shearVelocity, imageY, errorFlag, periodicBoxSize, invPeriodicBoxSize, periodicBoxVecX, \
        periodicBoxVecY, periodicBoxVecZ, thermostatTerms, computeEnergy, &energy, exclusionStart, exclusionPartner

KERNEL void dpdPairs(GLOBAL const real4* RESTRICT posq, GLOBAL const mixed4* RESTRICT velm, GLOBAL const int* RESTRICT atomIndex,
        GLOBAL const int4* RESTRICT info, GLOBAL const mixed4* RESTRICT siteVelocity, GLOBAL const real4* RESTRICT table,
        GLOBAL mm_ulong* RESTRICT pairForce, GLOBAL mm_ulong* RESTRICT virialBuffer, mm_ulong stepKey, mixed invSqrtDt,
        GLOBAL const dpd_real* RESTRICT zigX, GLOBAL const dpd_real* RESTRICT zigF, int computeVirial,
        GLOBAL const int2* RESTRICT exclusionTiles, int numExclusionTiles, GLOBAL const int* RESTRICT tiles,
        GLOBAL const unsigned int* RESTRICT interactionCount, GLOBAL const int* RESTRICT interactingAtoms, unsigned int maxTiles,
        mixed shearVelocity, GLOBAL const int* RESTRICT imageY, GLOBAL int* RESTRICT errorFlag, DPD_BOX_ARGS,
        int thermostatTerms, int computeEnergy, GLOBAL mixed* RESTRICT energyPerThread,
        GLOBAL const int* RESTRICT exclusionStart, GLOBAL const int* RESTRICT exclusionPartner) {
    const int totalWarps = GLOBAL_SIZE / TILE_SIZE;
    const int warp = GLOBAL_ID / TILE_SIZE;
    const int tgx = GLOBAL_ID & (TILE_SIZE - 1);
    mm_long f1[3] = {0, 0, 0};
    mm_long vir[12] = {0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0};
    mixed energy = 0;  // this thread's pairs' conservative energy, in its fixed order
    unsigned int numTiles = interactionCount[0];
    if (numTiles <= maxTiles) {
        for (int tile = warp; tile < numExclusionTiles; tile += totalWarps) {
            int2 xy = exclusionTiles[tile];
            int atom1 = xy.x * TILE_SIZE + tgx;
            if (atom1 >= NUM_ATOMS)
                continue;
            for (int i = 0; i < TILE_SIZE; i++) {
                int atom2 = xy.y * TILE_SIZE + ((tgx + i) & (TILE_SIZE - 1));
                if (atom2 < NUM_ATOMS && (xy.x != xy.y || atom1 < atom2))
                    dpdOnePair(atom1, atom2, DPD_PAIR_ARGS);
            }
            dpdFlush(atom1, f1, pairForce);
        }
        for (int tile = warp; tile < (int) numTiles; tile += totalWarps) {
            int atom1 = tiles[tile] * TILE_SIZE + tgx;
            if (atom1 >= NUM_ATOMS)
                continue;
            for (int i = 0; i < TILE_SIZE; i++) {
                int atom2 = interactingAtoms[tile * TILE_SIZE + ((tgx + i) & (TILE_SIZE - 1))];
                if (atom2 < NUM_ATOMS)
                    dpdOnePair(atom1, atom2, DPD_PAIR_ARGS);
            }
            dpdFlush(atom1, f1, pairForce);
        }
    }
    else {
        // the list overflowed: every block pair (x <= y), until OpenMM enlarges the list
        int numPairs = NUM_BLOCKS * (NUM_BLOCKS + 1) / 2;
        for (int tile = warp; tile < numPairs; tile += totalWarps) {
            int x = 0, rest = tile;
            while (rest >= NUM_BLOCKS - x) {
                rest -= NUM_BLOCKS - x;
                x++;
            }
            int y = x + rest;
            int atom1 = x * TILE_SIZE + tgx;
            if (atom1 >= NUM_ATOMS)
                continue;
            for (int i = 0; i < TILE_SIZE; i++) {
                int atom2 = y * TILE_SIZE + ((tgx + i) & (TILE_SIZE - 1));
                if (atom2 < NUM_ATOMS && (x != y || atom1 < atom2))
                    dpdOnePair(atom1, atom2, DPD_PAIR_ARGS);
            }
            dpdFlush(atom1, f1, pairForce);
        }
    }
    if (computeVirial)
        for (int q = 0; q < 12; q++)
            if (vir[q] != 0)
                ATOMIC_ADD(&virialBuffer[q], (mm_ulong) vir[q]);
    if (computeEnergy)
        energyPerThread[GLOBAL_ID] = energy;
}

/* The evaluation's forces into OpenMM's buffer, and, where keep (the step's evaluation), kept
   by original index with the positions they belong to (for a query between steps and getLast). */
KERNEL void dpdAddForces(GLOBAL const mm_long* RESTRICT pairForce, GLOBAL mm_long* RESTRICT forceBuffer,
        GLOBAL const int* RESTRICT atomIndex, GLOBAL mm_long* RESTRICT lastForce, GLOBAL const real4* RESTRICT posq,
        GLOBAL real4* RESTRICT savedPosq, int keep, int forceSign) {
    for (int i = GLOBAL_ID; i < NUM_ATOMS; i += GLOBAL_SIZE) {
        int orig = atomIndex[i];
        for (int k = 0; k < 3; k++) {
            mm_long f = pairForce[i + k * PADDED_NUM_ATOMS];
            forceBuffer[i + k * PADDED_NUM_ATOMS] += forceSign < 0 ? -f : f;
            if (keep)
                lastForce[orig + k * PADDED_NUM_ATOMS] = f;
        }
        if (keep)
            savedPosq[orig] = posq[i];
    }
}

/* The kept forces of the last evaluation into OpenMM's buffer, in the order of the moment. */
KERNEL void dpdAddLastForces(GLOBAL const mm_long* RESTRICT lastForce, GLOBAL mm_long* RESTRICT forceBuffer,
        GLOBAL const int* RESTRICT atomIndex) {
    for (int i = GLOBAL_ID; i < NUM_ATOMS; i += GLOBAL_SIZE) {
        int orig = atomIndex[i];
        for (int k = 0; k < 3; k++)
            forceBuffer[i + k * PADDED_NUM_ATOMS] += lastForce[orig + k * PADDED_NUM_ATOMS];
    }
}

KERNEL void dpdComparePositions(GLOBAL const real4* RESTRICT posq, GLOBAL const real4* RESTRICT saved,
        GLOBAL const int* RESTRICT atomIndex, GLOBAL int* RESTRICT differs) {
    for (int i = GLOBAL_ID; i < NUM_ATOMS; i += GLOBAL_SIZE) {
        real4 a = posq[i], b = saved[atomIndex[i]];
        if (a.x != b.x || a.y != b.y || a.z != b.z)
            differs[0] = 1;
    }
}

/* The predictor velocity v + lambda dt a(t) of every atom (a(t) kept by original index), for
   an evaluation that forms it itself (DPDPairForce::evaluationParameter). */
KERNEL void dpdPredict(GLOBAL const mixed4* RESTRICT velm, GLOBAL const int* RESTRICT atomIndex,
        GLOBAL const mixed4* RESTRICT acceleration, mixed lambdaDt, GLOBAL mixed4* RESTRICT predicted) {
    for (int i = GLOBAL_ID; i < NUM_ATOMS; i += GLOBAL_SIZE) {
        mixed4 v = velm[i];
        mixed4 a = acceleration[atomIndex[i]];
        predicted[i] = make_mixed4(v.x + a.x * lambdaDt, v.y + a.y * lambdaDt, v.z + a.z * lambdaDt, v.w);
    }
}

/* a(t) = F/m of the last evaluation (lastForce, by original index) and the positions it
   belongs to, for the next predicted evaluation.  F/m as OpenMM's CustomIntegrator computes the
   script's f31/m (its force scale 1/0xFFFFFFFF, its mass 1/w), so that an a(t) taken from the
   integrator after a checkpoint is the one the kernel would have kept. */
KERNEL void dpdKeepAcceleration(GLOBAL const mm_long* RESTRICT lastForce, GLOBAL const mixed4* RESTRICT velm,
        GLOBAL const int* RESTRICT atomIndex, GLOBAL mixed4* RESTRICT acceleration, GLOBAL const real4* RESTRICT posq,
        GLOBAL real4* RESTRICT stepPosq) {
    const mixed forceScale = ((mixed) 1) / 0xFFFFFFFF;
    for (int i = GLOBAL_ID; i < NUM_ATOMS; i += GLOBAL_SIZE) {
        int orig = atomIndex[i];
        mixed w = velm[i].w;
        mixed mass = RECIP(w);
        acceleration[orig] = w == 0 ? make_mixed4(0, 0, 0, 0)
                                    : make_mixed4(forceScale * lastForce[orig] / mass,
                                                  forceScale * lastForce[orig + PADDED_NUM_ATOMS] / mass,
                                                  forceScale * lastForce[orig + 2 * PADDED_NUM_ATOMS] / mass, 0);
        stepPosq[orig] = posq[i];
    }
}

/* The velocities by original index (those the last evaluation answers a query at). */
KERNEL void dpdSaveVelocities(GLOBAL const mixed4* RESTRICT velm, GLOBAL const int* RESTRICT atomIndex,
        GLOBAL mixed4* RESTRICT saved) {
    for (int i = GLOBAL_ID; i < NUM_ATOMS; i += GLOBAL_SIZE)
        saved[atomIndex[i]] = velm[i];
}

/* Whether the positions or velocities differ from saved ones (by original index). */
KERNEL void dpdCompareState(GLOBAL const real4* RESTRICT posq, GLOBAL const real4* RESTRICT savedPosq,
        GLOBAL const mixed4* RESTRICT velm, GLOBAL const mixed4* RESTRICT savedVelm, GLOBAL const int* RESTRICT atomIndex,
        GLOBAL int* RESTRICT differs) {
    for (int i = GLOBAL_ID; i < NUM_ATOMS; i += GLOBAL_SIZE) {
        int orig = atomIndex[i];
        real4 x = posq[i], xSaved = savedPosq[orig];
        mixed4 v = velm[i], vSaved = savedVelm[orig];
        if (x.x != xSaved.x || x.y != xSaved.y || x.z != xSaved.z || v.x != vSaved.x || v.y != vSaved.y ||
            v.z != vSaved.z)
            differs[0] = 1;
    }
}

/* The positions by original index (those an a(t) taken from the integrator belongs to). */
KERNEL void dpdSavePositions(GLOBAL const real4* RESTRICT posq, GLOBAL const int* RESTRICT atomIndex,
        GLOBAL real4* RESTRICT saved) {
    for (int i = GLOBAL_ID; i < NUM_ATOMS; i += GLOBAL_SIZE)
        saved[atomIndex[i]] = posq[i];
}


/* The step's drift (dpd_verlet.h) of every atom with a mass, from a(t) kept by original index,
   which is also kept for the kick (kickFrom, by original index: the evaluation between them
   may reorder the atoms); positions in OpenMM's layout (mixed: posq + posqCorrection). */
KERNEL void dpdDriftAtoms(GLOBAL real4* RESTRICT posq, GLOBAL const mixed4* RESTRICT velm,
        GLOBAL const int* RESTRICT atomIndex, GLOBAL const mixed4* RESTRICT acceleration,
        GLOBAL mixed4* RESTRICT kickFrom, mixed dt
#ifdef USE_MIXED_PRECISION
        , GLOBAL real4* RESTRICT posqCorrection
#endif
        ) {
    for (int i = GLOBAL_ID; i < NUM_ATOMS; i += GLOBAL_SIZE) {
        int orig = atomIndex[i];
        mixed4 a = acceleration[orig];
        kickFrom[orig] = a;
        mixed4 v = velm[i];
        if (v.w == 0)
            continue;
#ifdef USE_MIXED_PRECISION
        real4 high = posq[i], low = posqCorrection[i];
        mixed4 x = make_mixed4(high.x + (mixed) low.x, high.y + (mixed) low.y, high.z + (mixed) low.z, high.w);
#else
        real4 x = posq[i];
#endif
        x.x = dpdDrift(x.x, v.x, a.x, dt);
        x.y = dpdDrift(x.y, v.y, a.y, dt);
        x.z = dpdDrift(x.z, v.z, a.z, dt);
#ifdef USE_MIXED_PRECISION
        posq[i] = make_real4((real) x.x, (real) x.y, (real) x.z, high.w);
        posqCorrection[i] = make_real4(x.x - (real) x.x, x.y - (real) x.y, x.z - (real) x.z, 0);
#else
        posq[i] = x;
#endif
    }
}

/* The step's kick (dpd_verlet.h) of every atom with a mass, from a(t) (kickFrom) and a(t + dt)
   (acceleration), both by original index. */
KERNEL void dpdKickAtoms(GLOBAL mixed4* RESTRICT velm, GLOBAL const int* RESTRICT atomIndex,
        GLOBAL const mixed4* RESTRICT kickFrom, GLOBAL const mixed4* RESTRICT acceleration, mixed dt, mixed lambda) {
    for (int i = GLOBAL_ID; i < NUM_ATOMS; i += GLOBAL_SIZE) {
        mixed4 v = velm[i];
        if (v.w == 0)
            continue;
        int orig = atomIndex[i];
        mixed4 a = kickFrom[orig], next = acceleration[orig];
        v.x = dpdKick(v.x, a.x, next.x, dt, lambda);
        v.y = dpdKick(v.y, a.y, next.y, dt, lambda);
        v.z = dpdKick(v.z, a.z, next.z, dt, lambda);
        velm[i] = v;
    }
}
