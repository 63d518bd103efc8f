/*
 * The counter-based DPD pair noise: theta_ij, a pure function of (seed, step, min(i,j), max(i,j)).
 *
 * ONE source for the host (the Reference kernel, compiled as C++) and the device (prepended to
 * the common-compute kernels, compiled by OpenMM as OpenCL or CUDA).  It is the same algorithm,
 * operation for operation, as openmm_dpd/_kernels.py (_mix64, _step_key, _gaussian): the
 * SplitMix64 finaliser chained over the keys and Marsaglia & Tsang's 128-strip ziggurat whose
 * tables (x_k, f(x_k)) are NOT written here: they are computed once in Python and handed to
 * the native force, so the two routes share one definition (tests/test_native.py compares
 * theta bit for bit, wedge and tail paths included).
 *
 * The includer defines: DPD_FN (function qualifier), DPD_GLOBAL (table address space),
 * dpd_u64 (64-bit unsigned), dpd_real (the noise's floating type), DPD_LOG, DPD_EXP and
 * DPD_U64(literal).
 */

DPD_FN dpd_u64 dpdMix64(dpd_u64 z) {
    z = (z ^ (z >> 30)) * DPD_U64(0xBF58476D1CE4E5B9);
    z = (z ^ (z >> 27)) * DPD_U64(0x94D049BB133111EB);
    return z ^ (z >> 31);
}

/* The per-step part of the key: constant over all pairs of one evaluation. */
DPD_FN dpd_u64 dpdStepKey(dpd_u64 seed, dpd_u64 step) {
    const dpd_u64 golden = DPD_U64(0x9E3779B97F4A7C15);
    return dpdMix64(dpdMix64(seed + golden) + step * golden);
}

/* The pair's first hash, from the key of one step and the pair (lo <= hi). */
DPD_FN dpd_u64 dpdPairHash(dpd_u64 stepKey, dpd_u64 lo, dpd_u64 hi) {
    const dpd_u64 golden = DPD_U64(0x9E3779B97F4A7C15);
    return dpdMix64(dpdMix64(stepKey + lo * golden) + hi * golden);
}

/*
 * One try of the ziggurat on hash h: its signed value in *theta, and whether it falls in the
 * strip's rectangle under the curve (~99 % of first tries), when it is the normal.
 */
DPD_FN int dpdZigguratRectangle(dpd_u64 h, DPD_GLOBAL const dpd_real* zigX, dpd_real* theta) {
    const dpd_real twoPowM53 = (dpd_real) 1.1102230246251565e-16;
    int strip = (int) (h & DPD_U64(127));
    int negative = (int) ((h >> 7) & DPD_U64(1));
    dpd_real z = (dpd_real) (h >> 11) * twoPowM53 * zigX[strip];
    *theta = negative ? -z : z;
    return z < zigX[strip + 1];
}

/* The standard normal of a pair's first hash h (the ziggurat; re-hashes where it must). */
DPD_FN dpd_real dpdGaussianOfHash(dpd_u64 h, DPD_GLOBAL const dpd_real* zigX, DPD_GLOBAL const dpd_real* zigF) {
    const dpd_u64 golden = DPD_U64(0x9E3779B97F4A7C15);
    const dpd_real twoPowM53 = (dpd_real) 1.1102230246251565e-16;
    const dpd_real tailStart = zigX[1];
    while (1) {
        dpd_real theta;
        if (dpdZigguratRectangle(h, zigX, &theta))
            return theta;
        int strip = (int) (h & DPD_U64(127));
        int negative = (int) ((h >> 7) & DPD_U64(1));
        dpd_real z = negative ? -theta : theta;
        h = dpdMix64(h + golden);
        if (strip == 0) {
            while (1) {
                dpd_real u1 = ((dpd_real) (h >> 11) + (dpd_real) 0.5) * twoPowM53;
                h = dpdMix64(h + golden);
                dpd_real u2 = ((dpd_real) (h >> 11) + (dpd_real) 0.5) * twoPowM53;
                h = dpdMix64(h + golden);
                dpd_real t = -DPD_LOG(u1) / tailStart;
                if ((dpd_real) -2.0 * DPD_LOG(u2) > t * t)
                    return negative ? -(tailStart + t) : tailStart + t;
            }
        }
        dpd_real y = zigF[strip] + (dpd_real) (h >> 11) * twoPowM53 * (zigF[strip + 1] - zigF[strip]);
        if (y < DPD_EXP((dpd_real) -0.5 * z * z))
            return negative ? -z : z;
        h = dpdMix64(h + golden);
    }
}

/* A standard normal from the key of one step and the pair (lo <= hi). */
DPD_FN dpd_real dpdGaussian(dpd_u64 stepKey, dpd_u64 lo, dpd_u64 hi, DPD_GLOBAL const dpd_real* zigX,
                            DPD_GLOBAL const dpd_real* zigF) {
    return dpdGaussianOfHash(dpdPairHash(stepKey, lo, hi), zigX, zigF);
}
