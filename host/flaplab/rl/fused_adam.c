/* torch's foreach Adam step (CPU, float32, no weight decay, no amsgrad, beta1 > 0.5) in one pass
 * over each tensor, optionally with SB3's soft target update of the stepped parameter in the same
 * pass. flaplab.rl.fused_adam loads it (ctypes) and checks it against torch before it uses it.
 *
 * Per element, the operations and roundings of torch's CPU kernels in their order (each
 * intermediate a float rounded once; fmaf where torch's AVX2 kernels fuse a multiply-add: lerp_
 * and add_ with alpha call fmadd, and torch's build contracts addcmul_'s multiply-add, in the
 * vector loop and the scalar tail alike, as comparing the bits shows):
 *   step        = step + 1, and the bias corrections from it as torch's Python computes them
 *   exp_avg     = fma(1 - beta1, grad - exp_avg, exp_avg)        lerp_ (its weight < 0.5)
 *   exp_avg_sq  = fma((1 - beta2) * grad, grad, exp_avg_sq * beta2)   mul_, addcmul_
 *   denom       = SQRT(exp_avg_sq) / bias_correction2_sqrt + eps  sqrt, div_, add_
 *   param       = param + (step_size * exp_avg) / denom           addcdiv_
 *   target      = fma(param, tau, target * (1 - tau))             mul_, add_(alpha=tau)
 * SQRT is torch's own: with MKL, torch's sqrt of a float tensor is MKL's vmsSqrt (not always
 * correctly rounded), so the caller passes that function; without one it is sqrtf. Compiled with
 * -ffp-contract=off: no fusion but the written fmaf. */
#include <math.h>
#include <stddef.h>
#include <stdint.h>

#define FLA_EXPORT __attribute__((visibility("default")))

/* MKL's vmsSqrt(n, in, out, mode) */
typedef void (*fla_sqrt_fn)(int n, const float* in, float* out, long long mode);

/* version of the calling convention below; the Python side refuses any other */
FLA_EXPORT int fla_adam_abi(void) {
  return 3;
}

/* elements per chunk: the chunk's streams stay in the L1 cache between the two loops */
#define FLA_CHUNK 512

#define FLA_ADAM_ARGS                                                                          \
  size_t n_tensors, const int64_t *restrict numel, void *const *restrict ptrs, int has_target, \
      double lr, double beta1, double beta2, double eps, double tau, fla_sqrt_fn sqrt_fn,      \
      long long sqrt_mode

#define FLA_ADAM_BODY                                                                     \
  /* torch rounds each Python scalar to float once */                                     \
  const float w1 = (float)(1.0 - beta1), b2 = (float)beta2, c2 = (float)(1.0 - beta2);    \
  const float ep = (float)eps, keep = (float)(1.0 - tau), ta = (float)tau;                \
  float root[FLA_CHUNK];                                                                  \
  for (size_t k = 0; k < n_tensors; ++k) {                                                \
    float* restrict p = (float*)ptrs[k];                                                  \
    const float* restrict g = (const float*)ptrs[n_tensors + k];                          \
    float* restrict m = (float*)ptrs[2 * n_tensors + k];                                  \
    float* restrict v = (float*)ptrs[3 * n_tensors + k];                                  \
    float* restrict step = (float*)ptrs[4 * n_tensors + k];                               \
    float* restrict t = has_target ? (float*)ptrs[5 * n_tensors + k] : NULL;              \
    /* torch's Adam: the float32 step counter + 1, then in Python (double, libm's pow) */ \
    /* 1 - beta1 ** step, (lr / that) * -1 and (1 - beta2 ** step) ** 0.5 */              \
    const float count = *step + 1.0f;                                                     \
    *step = count;                                                                        \
    const float ss = (float)((lr / (1.0 - pow(beta1, (double)count))) * -1.0);            \
    const float bc = (float)pow(1.0 - pow(beta2, (double)count), 0.5);                    \
    for (int64_t i0 = 0; i0 < numel[k]; i0 += FLA_CHUNK) {                                \
      const int n = (int)(numel[k] - i0 < FLA_CHUNK ? numel[k] - i0 : FLA_CHUNK);         \
      float* restrict pc = p + i0;                                                        \
      const float* restrict gc = g + i0;                                                  \
      float* restrict mc = m + i0;                                                        \
      float* restrict vc = v + i0;                                                        \
      for (int i = 0; i < n; ++i) {                                                       \
        const float gi = gc[i];                                                           \
        mc[i] = fmaf(w1, gi - mc[i], mc[i]);                                              \
        vc[i] = fmaf(c2 * gi, gi, vc[i] * b2);                                            \
      }                                                                                   \
      if (sqrt_fn != NULL) {                                                              \
        sqrt_fn(n, vc, root, sqrt_mode);                                                  \
      } else {                                                                            \
        for (int i = 0; i < n; ++i) root[i] = sqrtf(vc[i]);                               \
      }                                                                                   \
      for (int i = 0; i < n; ++i) pc[i] = pc[i] + (ss * mc[i]) / (root[i] / bc + ep);     \
      if (t != NULL) {                                                                    \
        float* restrict tc = t + i0;                                                      \
        for (int i = 0; i < n; ++i) tc[i] = fmaf(pc[i], ta, tc[i] * keep);                \
      }                                                                                   \
    }                                                                                     \
  }

__attribute__((target("avx2,fma"))) static void adam_avx2(FLA_ADAM_ARGS) {
  FLA_ADAM_BODY
}

static void adam_generic(FLA_ADAM_ARGS){FLA_ADAM_BODY}

/* One Adam step (lr, betas, eps) of n_tensors tensors, then, if has_target, the soft update
 * target <- target * (1 - tau) + tau * param. ptrs holds n_tensors pointers to each of: param,
 * grad, exp_avg, exp_avg_sq (float32, contiguous, numel[k] elements each), the step counter
 * (one float32), and with has_target the target (like param). sqrt_fn: MKL's vmsSqrt with
 * sqrt_mode, or NULL for sqrtf. */
FLA_EXPORT void fla_adam_step(FLA_ADAM_ARGS) {
  if (__builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma")) {
    adam_avx2(n_tensors, numel, ptrs, has_target, lr, beta1, beta2, eps, tau, sqrt_fn, sqrt_mode);
  } else {
    adam_generic(n_tensors, numel, ptrs, has_target, lr, beta1, beta2, eps, tau, sqrt_fn,
                 sqrt_mode);
  }
}
