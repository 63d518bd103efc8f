/*
 * Device kernels of DPDPairForce (OpenMM common compute: compiled as OpenCL or CUDA).
 * Prepended by the host: the defines (NUM_TYPES, NUM_ATOMS, NUM_BLOCKS, TILE_SIZE,
 * CONSERVATIVE) and the shared sources openmm_dpd/internal/dpd_noise.h and dpd_rigid.h (native/openmmapi/include).
 *
 * The pair walk follows OpenMM's neighbour list: the fixed tiles (the diagonal blocks and
 * those holding exclusions of other forces), then the interacting tiles of the list, each
 * pair once; where the list overflowed (it is enlarged for the next step), every block pair.
 * Tiles are dealt to warps statically and forces and virial are summed in 64-bit fixed
 * point, so every evaluation of one state gives the same numbers on a device.
 */

DEVICE int dpdInternal(int original, GLOBAL const int* RESTRICT internalIndex) {
    return internalIndex[original];
}

DEVICE mixed3 dpdMinimumImage(mixed3 d, real4 periodicBoxSize, real4 invPeriodicBoxSize) {
    d.x -= floor(d.x * invPeriodicBoxSize.x + (mixed) 0.5) * periodicBoxSize.x;
    d.y -= floor(d.y * invPeriodicBoxSize.y + (mixed) 0.5) * periodicBoxSize.y;
    d.z -= floor(d.z * invPeriodicBoxSize.z + (mixed) 0.5) * periodicBoxSize.z;
    return d;
}

KERNEL void dpdInvertIndex(GLOBAL const int* RESTRICT atomIndex, GLOBAL int* RESTRICT internalIndex) {
    for (int i = GLOBAL_ID; i < NUM_ATOMS; i += GLOBAL_SIZE)
        internalIndex[atomIndex[i]] = i;
}

/* Per body: centre, V and omega = I^-1 L of its frame (3 or 4 equal masses; frames.w < 0 for 3). */
KERNEL void dpdBodyMotion(int numBodies, GLOBAL const int4* RESTRICT frames, GLOBAL const int* RESTRICT internalIndex,
        GLOBAL const real4* RESTRICT posq, GLOBAL const mixed4* RESTRICT velm, GLOBAL mixed4* RESTRICT bodyCentre,
        GLOBAL mixed4* RESTRICT bodyVelocity, GLOBAL mixed4* RESTRICT bodyOmega, real4 periodicBoxSize, real4 invPeriodicBoxSize) {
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
            d[p] = dpdMinimumImage(make_mixed3(x.x - first.x, x.y - first.y, x.z - first.z), periodicBoxSize, invPeriodicBoxSize);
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
        GLOBAL const mixed4* RESTRICT bodyOmega, GLOBAL mixed4* RESTRICT siteVelocity, real4 periodicBoxSize, real4 invPeriodicBoxSize) {
    for (int k = GLOBAL_ID; k < numSites; k += GLOBAL_SIZE) {
        int2 site = sites[k];
        real4 x = posq[dpdInternal(site.x, internalIndex)];
        mixed4 c = bodyCentre[site.y];
        mixed3 d = dpdMinimumImage(make_mixed3(x.x - c.x, x.y - c.y, x.z - c.z), periodicBoxSize, invPeriodicBoxSize);
        mixed4 V = bodyVelocity[site.y];
        mixed4 w = bodyOmega[site.y];
        siteVelocity[site.x] = make_mixed4(V.x + w.y * d.z - w.z * d.y, V.y + w.z * d.x - w.x * d.z, V.z + w.x * d.y - w.y * d.x, 0);
    }
}

/* One pair: its force on atom1 summed into f1, on atom2 added at once; the virial into vir. */
DEVICE void dpdPair(int atom1, int atom2, GLOBAL const real4* RESTRICT posq, GLOBAL const mixed4* RESTRICT velm,
        GLOBAL const int* RESTRICT atomIndex, GLOBAL const int4* RESTRICT info, GLOBAL const mixed4* RESTRICT siteVelocity,
        GLOBAL const real4* RESTRICT table, GLOBAL mm_ulong* RESTRICT pairForce, mm_ulong stepKey, mixed invSqrtDt,
        GLOBAL const dpd_real* RESTRICT zigX, GLOBAL const dpd_real* RESTRICT zigF, int computeVirial, mm_long* f1,
        mm_long* vir, real4 periodicBoxSize, real4 invPeriodicBoxSize, real4 periodicBoxVecX, real4 periodicBoxVecY,
        real4 periodicBoxVecZ) {
    int orig1 = atomIndex[atom1];
    int orig2 = atomIndex[atom2];
    int4 p1 = info[orig1];
    int4 p2 = info[orig2];
    if (p1.z < 0 || p2.z < 0 || (p1.y >= 0 && p1.y == p2.y))
        return;  // an inert particle, or a pair inside one body
    real4 q1 = posq[atom1];
    real4 q2 = posq[atom2];
    real3 delta = make_real3(q1.x - q2.x, q1.y - q2.y, q1.z - q2.z);
    APPLY_PERIODIC_TO_DELTA(delta)
    real r2 = delta.x * delta.x + delta.y * delta.y + delta.z * delta.z;
    real4 t = table[p1.x * NUM_TYPES + p2.x];  // gamma, sigma, a, r_cut
    if (r2 >= t.w * t.w || r2 == 0)
        return;
    real r = SQRT(r2);
    real invR = (real) 1 / r;
    real ex = delta.x * invR, ey = delta.y * invR, ez = delta.z * invR;
    real w = (real) 1 - r / t.w;
    mixed4 v1 = (p1.y >= 0 ? siteVelocity[orig1] : velm[atom1]);
    mixed4 v2 = (p2.y >= 0 ? siteVelocity[orig2] : velm[atom2]);
    real eDotV = ex * (real) (v1.x - v2.x) + ey * (real) (v1.y - v2.y) + ez * (real) (v1.z - v2.z);
    mm_ulong lo = (mm_ulong) min(p1.z, p2.z);
    mm_ulong hi = (mm_ulong) max(p1.z, p2.z);
    real theta = (real) dpdGaussian(stepKey, lo, hi, zigX, zigF);
    real fDR = (-t.x * w * eDotV + t.y * theta * (real) invSqrtDt) * w;
    real fC = t.z * w;
#ifdef CONSERVATIVE
    real f = fDR + fC;
#else
    real f = fDR;
#endif
    real fx = f * ex, fy = f * ey, fz = f * ez;
    f1[0] += realToFixedPoint(fx);
    f1[1] += realToFixedPoint(fy);
    f1[2] += realToFixedPoint(fz);
    ATOMIC_ADD(&pairForce[atom2], (mm_ulong) realToFixedPoint(-fx));
    ATOMIC_ADD(&pairForce[atom2 + PADDED_NUM_ATOMS], (mm_ulong) realToFixedPoint(-fy));
    ATOMIC_ADD(&pairForce[atom2 + 2 * PADDED_NUM_ATOMS], (mm_ulong) realToFixedPoint(-fz));
    if (computeVirial) {
        real ee[6] = {ex * ex, ey * ey, ez * ez, ex * ey, ex * ez, ey * ez};
        real cr = fC * r, dr = fDR * r;
        for (int q = 0; q < 6; q++) {
            vir[q] += realToFixedPoint(cr * ee[q]);
            vir[6 + q] += realToFixedPoint(dr * ee[q]);
        }
    }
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
        computeVirial, f1, vir, periodicBoxSize, invPeriodicBoxSize, periodicBoxVecX, periodicBoxVecY, periodicBoxVecZ

KERNEL void dpdPairs(GLOBAL const real4* RESTRICT posq, GLOBAL const mixed4* RESTRICT velm, GLOBAL const int* RESTRICT atomIndex,
        GLOBAL const int4* RESTRICT info, GLOBAL const mixed4* RESTRICT siteVelocity, GLOBAL const real4* RESTRICT table,
        GLOBAL mm_ulong* RESTRICT pairForce, GLOBAL mm_ulong* RESTRICT virialBuffer, mm_ulong stepKey, mixed invSqrtDt,
        GLOBAL const dpd_real* RESTRICT zigX, GLOBAL const dpd_real* RESTRICT zigF, int computeVirial,
        GLOBAL const int2* RESTRICT exclusionTiles, int numExclusionTiles, GLOBAL const int* RESTRICT tiles,
        GLOBAL const unsigned int* RESTRICT interactionCount, GLOBAL const int* RESTRICT interactingAtoms, unsigned int maxTiles,
        real4 periodicBoxSize, real4 invPeriodicBoxSize, real4 periodicBoxVecX, real4 periodicBoxVecY, real4 periodicBoxVecZ) {
    const int totalWarps = GLOBAL_SIZE / TILE_SIZE;
    const int warp = GLOBAL_ID / TILE_SIZE;
    const int tgx = GLOBAL_ID & (TILE_SIZE - 1);
    mm_long f1[3] = {0, 0, 0};
    mm_long vir[12] = {0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0};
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
                    dpdPair(atom1, atom2, DPD_PAIR_ARGS);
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
                    dpdPair(atom1, atom2, DPD_PAIR_ARGS);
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
                    dpdPair(atom1, atom2, DPD_PAIR_ARGS);
            }
            dpdFlush(atom1, f1, pairForce);
        }
    }
    if (computeVirial)
        for (int q = 0; q < 12; q++)
            if (vir[q] != 0)
                ATOMIC_ADD(&virialBuffer[q], (mm_ulong) vir[q]);
}

KERNEL void dpdAddForces(GLOBAL const mm_long* RESTRICT pairForce, GLOBAL mm_long* RESTRICT forceBuffer) {
    for (int i = GLOBAL_ID; i < 3 * PADDED_NUM_ATOMS; i += GLOBAL_SIZE)
        forceBuffer[i] += pairForce[i];
}

KERNEL void dpdComparePositions(GLOBAL const real4* RESTRICT posq, GLOBAL const real4* RESTRICT saved, GLOBAL int* RESTRICT differs) {
    for (int i = GLOBAL_ID; i < NUM_ATOMS; i += GLOBAL_SIZE) {
        real4 a = posq[i], b = saved[i];
        if (a.x != b.x || a.y != b.y || a.z != b.z)
            differs[0] = 1;
    }
}
