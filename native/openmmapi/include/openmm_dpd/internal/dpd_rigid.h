/*
 * A rigid body's angular velocity from its frame: omega = I^-1 L with I = tr(S) 1 - S, S the
 * frame's second moments about its centre and L its angular momentum (unit masses: they
 * cancel).  One source for the host (Reference kernel) and the device (common kernel), the
 * same rigid motion as openmm_dpd.rigid.RigidBodies.rigid_motion.  The includer defines
 * DPD_FN and dpd_real (see dpd_noise.h).
 */

DPD_FN void dpdAngularVelocity(dpd_real s[3][3], const dpd_real L[3], dpd_real w[3]) {
    dpd_real tr = s[0][0] + s[1][1] + s[2][2];
    dpd_real I[3][3];
    for (int r = 0; r < 3; r++)
        for (int c = 0; c < 3; c++)
            I[r][c] = (r == c ? tr : (dpd_real) 0) - s[r][c];
    dpd_real c00 = I[1][1] * I[2][2] - I[1][2] * I[2][1];
    dpd_real c01 = I[1][2] * I[2][0] - I[1][0] * I[2][2];
    dpd_real c02 = I[1][0] * I[2][1] - I[1][1] * I[2][0];
    dpd_real det = I[0][0] * c00 + I[0][1] * c01 + I[0][2] * c02;
    dpd_real inv[3][3] = {{c00, I[0][2] * I[2][1] - I[0][1] * I[2][2], I[0][1] * I[1][2] - I[0][2] * I[1][1]},
                          {c01, I[0][0] * I[2][2] - I[0][2] * I[2][0], I[0][2] * I[1][0] - I[0][0] * I[1][2]},
                          {c02, I[0][1] * I[2][0] - I[0][0] * I[2][1], I[0][0] * I[1][1] - I[0][1] * I[1][0]}};
    for (int r = 0; r < 3; r++)
        w[r] = (inv[r][0] * L[0] + inv[r][1] * L[1] + inv[r][2] * L[2]) / det;
}

/*
 * A frame's rigid motion: `count` (3 or 4) equal masses with offsets d[p] from member 0 (the
 * minimum images; replaced in place by the offsets from the frame's centre) and velocities
 * v[p].  Gives the centre's offset from member 0 (mean), the frame's velocity V (vmean) and
 * omega = I^-1 L (see dpdAngularVelocity), in the operations and order of the Reference
 * kernel's siteVelocities.
 */
DPD_FN void dpdFrameMotion(int count, dpd_real d[4][3], dpd_real v[4][3], dpd_real mean[3], dpd_real vmean[3],
                           dpd_real w[3]) {
    for (int q = 0; q < 3; q++) {
        mean[q] = (dpd_real) 0;
        vmean[q] = (dpd_real) 0;
    }
    for (int p = 0; p < count; p++)
        for (int q = 0; q < 3; q++) {
            mean[q] += d[p][q];
            vmean[q] += v[p][q];
        }
    dpd_real scale = (dpd_real) 1 / (dpd_real) count;
    for (int q = 0; q < 3; q++) {
        mean[q] *= scale;
        vmean[q] *= scale;
    }
    dpd_real s[3][3] = {{0, 0, 0}, {0, 0, 0}, {0, 0, 0}};
    dpd_real L[3] = {0, 0, 0};
    for (int p = 0; p < count; p++) {
        dpd_real u[3];
        for (int q = 0; q < 3; q++) {
            d[p][q] -= mean[q];
            u[q] = v[p][q] - vmean[q];
        }
        L[0] += d[p][1] * u[2] - d[p][2] * u[1];
        L[1] += d[p][2] * u[0] - d[p][0] * u[2];
        L[2] += d[p][0] * u[1] - d[p][1] * u[0];
        for (int r = 0; r < 3; r++)
            for (int c = 0; c < 3; c++)
                s[r][c] += d[p][r] * d[p][c];
    }
    dpdAngularVelocity(s, L, w);
}

/* A site's velocity V + omega x d, d its offset from the frame's centre (minimum image). */
DPD_FN void dpdSiteVelocity(const dpd_real V[3], const dpd_real w[3], const dpd_real d[3], dpd_real out[3]) {
    out[0] = V[0] + (w[1] * d[2] - w[2] * d[1]);
    out[1] = V[1] + (w[2] * d[0] - w[0] * d[2]);
    out[2] = V[2] + (w[0] * d[1] - w[1] * d[0]);
}
