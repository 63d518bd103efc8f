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
