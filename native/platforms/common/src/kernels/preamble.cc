/* Definitions that let openmm_dpd/internal/dpd_noise.h, dpd_rigid.h, dpd_pair.h and dpd_verlet.h compile as device code (OpenCL or CUDA). */
#ifdef __OPENCL_VERSION__
#define DPD_U64(x) x##UL
#pragma OPENCL FP_CONTRACT OFF
#else
#define DPD_U64(x) x##ULL
#endif
#define DPD_FN DEVICE
#define DPD_GLOBAL GLOBAL
#define DPD_LOG log
#define DPD_EXP exp
typedef mm_ulong dpd_u64;
typedef mixed dpd_real;
#define DPD_SQRT SQRT
#define DPD_FLOOR floor
#define DPD_FINITE(x) isfinite(x)
typedef real dpd_preal;
