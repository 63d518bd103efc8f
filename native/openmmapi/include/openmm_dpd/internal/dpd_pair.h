/*
 * The DPD pair maths, written once: the Lees-Edwards (sheared) minimum image and the forces of
 * one pair, with their virial.  ONE source for the host (the Reference kernel, compiled as
 * C++ in double) and the device (prepended to the common-compute kernels, compiled by OpenMM
 * as OpenCL or CUDA in its `real` precision), in the style of dpd_noise.h.  The operations and
 * their order are those of openmm_dpd/_kernels.py (_slab_pairs), the numba route's kernel.
 *
 * The box is a = (lx, 0, 0), b = (tilt, ly, 0), c = (0, 0, lz): rectangular (tilt = 0) or
 * leaning along x as Lees-Edwards shear makes it.  The image of a particle one box up in y
 * sits one b further and moves with shearVelocity = gammaDot L_y more in x.
 *
 * The includer defines: DPD_FN (function qualifier), dpd_preal (the pair maths' floating
 * type), DPD_SQRT and DPD_FLOOR, DPD_FINITE(x) (1 where x is neither NaN nor infinite).
 */

/*
 * The sheared minimum image of d = x_i - x_j (replaced in place): first along b (which also
 * shifts x by the tilt), then along a and c.  Exact for every pair that has an image within
 * r_c whenever L_x, L_y, L_z > 2 r_c.  Returns n_y, how many boxes up j's image is: the pair's
 * relative x velocity is v_i,x - v_j,x - n_y * shearVelocity.
 */
DPD_FN dpd_preal dpdShearedImage(dpd_preal* dx, dpd_preal* dy, dpd_preal* dz, dpd_preal lx, dpd_preal ly,
                                 dpd_preal lz, dpd_preal invLx, dpd_preal invLy, dpd_preal invLz, dpd_preal tilt) {
    dpd_preal ny = DPD_FLOOR(*dy * invLy + (dpd_preal) 0.5);
    *dy -= ny * ly;
    *dx -= ny * tilt;
    *dx -= DPD_FLOOR(*dx * invLx + (dpd_preal) 0.5) * lx;
    *dz -= DPD_FLOOR(*dz * invLz + (dpd_preal) 0.5) * lz;
    return ny;
}

/* One pair's result: the unit vector e along x_i - x_j, r, and the forces on i along e. */
typedef struct {
    dpd_preal ex, ey, ez, r;
    dpd_preal fC;   /* conservative: a w */
    dpd_preal fDR;  /* dissipative + random: (-gamma w e.v + sigma theta / sqrt(dt)) w */
} DPDPair;

/*
 * The forces of one pair at the imaged separation (dx, dy, dz), r2 = |d|^2 with 0 < r2 < rc^2,
 * relative velocity (dvx, dvy, dvz) (the image offset already applied), the pair's table
 * entries gamma, sigma = sqrt(2 gamma kT), a, rc, its noise theta and 1/sqrt(dt).
 */
DPD_FN DPDPair dpdPairForce(dpd_preal dx, dpd_preal dy, dpd_preal dz, dpd_preal r2, dpd_preal dvx, dpd_preal dvy,
                            dpd_preal dvz, dpd_preal gamma, dpd_preal sigma, dpd_preal a, dpd_preal rc,
                            dpd_preal theta, dpd_preal invSqrtDt) {
    DPDPair p;
    p.r = DPD_SQRT(r2);
    dpd_preal invR = (dpd_preal) 1 / p.r;
    p.ex = dx * invR;
    p.ey = dy * invR;
    p.ez = dz * invR;
    dpd_preal w = (dpd_preal) 1 - p.r / rc;
    dpd_preal eDotV = p.ex * dvx + p.ey * dvy + p.ez * dvz;
    p.fDR = (-gamma * w * eDotV + sigma * theta * invSqrtDt) * w;
    p.fC = a * w;
    return p;
}

/* The pair's conservative energy a r_c w^2 / 2 (its force a w = -dU/dr), at r < rc. */
DPD_FN dpd_preal dpdPairEnergy(dpd_preal r, dpd_preal a, dpd_preal rc) {
    dpd_preal w = (dpd_preal) 1 - r / rc;
    return (dpd_preal) 0.5 * a * rc * w * w;
}

/* The force on i along e: D + R, plus the conservative part on the fused path. */
DPD_FN dpd_preal dpdPairTotal(DPDPair p, int conservative) {
    return conservative ? p.fDR + p.fC : p.fDR;
}

/* Whether the pair's force is a number (a blown-up run makes it NaN or infinite). */
DPD_FN int dpdPairFinite(DPDPair p, dpd_preal total) {
    return DPD_FINITE(total) && DPD_FINITE(p.fC) && DPD_FINITE(p.fDR);
}

/*
 * The pair's virial W_ab = r_a F_b in Voigt order (xx yy zz xy xz yz): conservative into
 * wC[6], dissipative + random into wDR[6].
 */
DPD_FN void dpdPairVirial(DPDPair p, dpd_preal* wC, dpd_preal* wDR) {
    dpd_preal ee[6] = {p.ex * p.ex, p.ey * p.ey, p.ez * p.ez, p.ex * p.ey, p.ex * p.ez, p.ey * p.ez};
    dpd_preal cr = p.fC * p.r, dr = p.fDR * p.r;
    for (int q = 0; q < 6; q++) {
        wC[q] = cr * ee[q];
        wDR[q] = dr * ee[q];
    }
}
