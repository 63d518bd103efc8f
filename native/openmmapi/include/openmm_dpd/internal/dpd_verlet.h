/*
 * The velocity-Verlet updates of one degree of freedom that the pair kernel makes itself where
 * it owns every force (DPDPairForce::evaluationParameter, marks 3 and 4), written once for the
 * host (Reference and CPU kernels, double) and the device (the common-compute kernels, in
 * OpenMM's `mixed` precision), in the style of dpd_pair.h.  The operations and their order are
 * those of DPDVerletIntegrator's script form (openmm_dpd/integrator.py), so the two forms run
 * the same trajectory bit for bit (tests/test_kernel_predictor.py).
 *
 * The includer defines DPD_FN (function qualifier) and dpd_real.
 */

/* The drift x + dt (v + dt/2 a(t)): the script's `x + dt*(v + 0.5*dt*a)`. */
DPD_FN dpd_real dpdDrift(dpd_real x, dpd_real v, dpd_real a, dpd_real dt) {
    return x + dt * (v + (dpd_real) 0.5 * dt * a);
}

/* The kick v + dt/2 (a(t) + a(t + dt)), rounded as the script form makes it from the predictor
   velocity it kept in v: `v + lambda_*dt*a`, then `v + (0.5 - lambda_)*dt*a + 0.5*dt*(f/m)`
   (so the two forms run the same trajectory bit for bit where their forces are the same). */
DPD_FN dpd_real dpdKick(dpd_real v, dpd_real a, dpd_real aNext, dpd_real dt, dpd_real lambda) {
    dpd_real predicted = v + lambda * dt * a;
    return predicted + ((dpd_real) 0.5 - lambda) * dt * a + (dpd_real) 0.5 * dt * aNext;
}
