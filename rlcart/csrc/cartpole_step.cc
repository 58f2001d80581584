// One auto-resetting VecEnv step of Gymnasium's CartPole-v1 for a batch of envs, as a
// single XLA FFI CPU kernel (rlcart/native.py builds and registers it; rlcart/vec.py calls
// it). It computes what VecEnv._local_step computes in JAX, in the same float32 operations
// and order, in one pass over the envs instead of more than twenty XLA kernels.
//
// The physics is rlcart.systems.cartpole.accelerations with no optional term (no friction,
// damping, tilt, wall or extra inertia) and Euler or semi-implicit Euler substeps; the
// sin/cos is rlcart.math._sincos_poly; the start of a reset is rlcart.streams.COUNTER's
// fold_in(key_e, k) followed by jax.random.uniform's float32 mapping, so env e's k-th
// start is the one the JAX path draws. Where the JAX path refills the start buffers of
// the whole batch when some env needs a second start, this kernel draws a start only for
// an env that resets and finds its buffered start taken (a cost per reset, not per
// batch); the state it leaves is the one the JAX step leaves. It also returns the step's
// reward sum and count of ended episodes per group of envs (VecEnv.rollout's per-step
// sums, which the JAX path takes as a reduction).

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <vector>

#include "xla/ffi/api/ffi.h"

#ifdef __AVX512F__
#include <immintrin.h>
#endif

namespace ffi = xla::ffi;

namespace {

constexpr uint32_t kGolden = 0x9E3779B9u;
constexpr uint32_t kC1 = 0x85EBCA6Bu;
constexpr uint32_t kC2 = 0xC2B2AE35u;

inline uint32_t Mix(uint32_t x) {  // lowbias32, as rlcart.streams._mix
  x ^= x >> 16;
  x *= 0x7FEB352Du;
  x ^= x >> 15;
  x *= 0x846CA68Bu;
  return x ^ (x >> 16);
}

inline uint32_t Words(uint32_t k0, uint32_t k1, uint32_t c) {  // rlcart.streams._words
  return Mix(k0 ^ Mix(k1 + c * kGolden + kC1));
}

inline float UniformBits(uint32_t bits, float low, float high) {  // jax.random.uniform, f32
  uint32_t f = (bits >> 9) | 0x3F800000u;
  float u;
  __builtin_memcpy(&u, &f, sizeof u);
  u -= 1.0f;
  float v = u * (high - low) + low;
  return v > low ? v : low;  // lax.max(minval, ...)
}

inline void SinCos(float theta, float* sin_out, float* cos_out) {  // rlcart.math._sincos_poly
  const float kTwoOverPi = 0.6366197723675814f;
  const float kPio2Hi = 1.5703125f, kPio2Mid = 4.837512969970703125e-4f,
              kPio2Lo = 7.54978995489188216e-8f;
  const float s0 = -1.6666654611e-1f, s1 = 8.3321608736e-3f, s2 = -1.9515295891e-4f;
  const float c0 = 4.166664568298827e-2f, c1 = -1.388731625493765e-3f,
              c2 = 2.443315711809948e-5f;
  float k = __builtin_rintf(theta * kTwoOverPi);  // round half to even, as jnp.round
  float r = ((theta - k * kPio2Hi) - k * kPio2Mid) - k * kPio2Lo;
  float r2 = r * r;
  float s = r + r * r2 * (s0 + r2 * (s1 + r2 * s2));
  float c = 1.0f - 0.5f * r2 + r2 * r2 * (c0 + r2 * (c1 + r2 * c2));
  int32_t q = static_cast<int32_t>(k);
  bool swap = (q & 1) == 1;
  float sn = swap ? c : s;
  float cs = swap ? s : c;
  *sin_out = (q & 2) == 2 ? -sn : sn;
  *cos_out = ((q + 1) & 2) == 2 ? -cs : cs;
}

struct Params {  // the constants the JAX step uses, already combined as it combines them
  float gravity, total_mass, pole_ml, half_length, pole_mass, inertia_factor, force_max, h,
      x_limit, theta_limit;
};

// The parameters are [..., 10]: one row shared by every env, or one row per env (or per
// block of envs, under vmap): env e reads row e / (envs / rows).
constexpr size_t kParams = 10;

inline Params ReadParams(const float* rows, size_t row) {
  const float* p = rows + row * kParams;
  return Params{p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7], p[8], p[9]};
}

// One substep of one env (rlcart.systems.cartpole.accelerations with no optional term, then
// rlcart.systems.integrators' Euler or semi-implicit Euler), in place. `action` is 0 or 1:
// rlcart.native.cartpole_step clips it as cartpole_v1's force does.
template <bool kSemiImplicit>
inline void Substep(const Params& p, int32_t action, float& x, float& x_dot, float& theta,
                    float& theta_dot) {
  float force = p.force_max * (2.0f * static_cast<float>(action) - 1.0f);
  float sin, cos;
  SinCos(theta, &sin, &cos);
  float theta_dot_sq = theta_dot * theta_dot;
  float temp = (force + p.pole_ml * theta_dot_sq * sin) / p.total_mass;
  float num = p.gravity * sin - cos * temp;
  float theta_ddot =
      num / (p.half_length * (p.inertia_factor - p.pole_mass * cos * cos / p.total_mass));
  float x_ddot = temp - p.pole_ml * theta_ddot * cos / p.total_mass;
  if (kSemiImplicit) {
    x_dot = x_dot + p.h * x_ddot;
    theta_dot = theta_dot + p.h * theta_ddot;
    x = x + p.h * x_dot;
    theta = theta + p.h * theta_dot;
  } else {
    x = x + p.h * x_dot;
    theta = theta + p.h * theta_dot;
    x_dot = x_dot + p.h * x_ddot;
    theta_dot = theta_dot + p.h * theta_ddot;
  }
}

// One env's whole transition (every substep), its episode's end, and its observation
// rows (both the final one and, until a reset overwrites it, the next one).
template <bool kSemiImplicit, bool kOneSubstep>
inline void StepEnv(const Params& p, int64_t substeps, int32_t limit, size_t e,
                    const int32_t* acts, const float* x, const float* xd, const float* th,
                    const float* thd, const int32_t* time, float* xo, float* xdo, float* tho,
                    float* thdo, int32_t* time_out, float* reward, bool* terminated,
                    bool* truncated, float* obs, float* final_obs) {
  float s0 = x[e], s1 = xd[e], s2 = th[e], s3 = thd[e];
  if (kOneSubstep) {
    Substep<kSemiImplicit>(p, acts[e], s0, s1, s2, s3);
  } else {
    for (int64_t i = 0; i < substeps; ++i) Substep<kSemiImplicit>(p, acts[e], s0, s1, s2, s3);
  }
  xo[e] = s0;
  xdo[e] = s1;
  tho[e] = s2;
  thdo[e] = s3;
  float size = std::fabs(s0) + std::fabs(s1) + std::fabs(s2) + std::fabs(s3);
  bool diverged = !(size < 1e8f);  // rlcart.env.DIVERGED_AT; NaN compares false
  terminated[e] = (std::fabs(s0) > p.x_limit) | (std::fabs(s2) > p.theta_limit) | diverged;
  int32_t t = time[e] + 1;
  time_out[e] = t;
  truncated[e] = t >= limit;
  reward[e] = 1.0f;
  final_obs[4 * e] = obs[4 * e] = s0;
  final_obs[4 * e + 1] = obs[4 * e + 1] = s1;
  final_obs[4 * e + 2] = obs[4 * e + 2] = s2;
  final_obs[4 * e + 3] = obs[4 * e + 3] = s3;
}

// StepEnv for every env. With shared parameters this is a plain elementwise loop, which the
// compiler vectorises (inputs and outputs may be the same buffers: XLA aliases them).
template <bool kSemiImplicit, bool kOneSubstep>
void StepEnvs(const float* pd, size_t rows, size_t envs, int64_t substeps, int32_t limit,
              const int32_t* acts, const float* x, const float* xd, const float* th,
              const float* thd, const int32_t* time, float* xo, float* xdo, float* tho,
              float* thdo, int32_t* time_out, float* reward, bool* terminated, bool* truncated,
              float* obs, float* final_obs) {
  if (rows == 1) {
    const Params p = ReadParams(pd, 0);
#pragma GCC ivdep
    for (size_t e = 0; e < envs; ++e) {
      StepEnv<kSemiImplicit, kOneSubstep>(p, substeps, limit, e, acts, x, xd, th, thd, time, xo,
                                          xdo, tho, thdo, time_out, reward, terminated,
                                          truncated, obs, final_obs);
    }
    return;
  }
  const size_t per_row = envs / rows;
  for (size_t e = 0; e < envs; ++e) {
    StepEnv<kSemiImplicit, kOneSubstep>(ReadParams(pd, e / per_row), substeps, limit, e, acts, x,
                                        xd, th, thd, time, xo, xdo, tho, thdo, time_out, reward,
                                        terminated, truncated, obs, final_obs);
  }
}

// Per-thread scratch space for the envs that reset in one call.
struct Scratch {
  std::vector<uint32_t> reset, k0, k1, count;
  std::vector<float> take;
  void Resize(size_t envs) {
    if (k0.size() >= envs) return;
    reset.resize(envs + 16);  // Compact stores sixteen lanes at a time
    k0.resize(envs);
    k1.resize(envs);
    count.resize(envs);
    take.resize(4 * envs);
  }
};

// Start number count[j] of the stream (k0[j], k1[j]) for each j < n, coordinate i into
// out[i * n + j]: rlcart.streams._fold_in, then jax.random.uniform's float32 mapping of the
// new key's first four words, as plain loops the compiler vectorises.
void DrawMany(size_t n, const uint32_t* __restrict k0, const uint32_t* __restrict k1,
              const uint32_t* __restrict count, float low, float high, float* __restrict out) {
  for (size_t j = 0; j < n; ++j) {
    uint32_t a = Words(k0[j], k1[j], count[j]);
    uint32_t b = Mix(a + k1[j] + kC2);
    for (uint32_t i = 0; i < 4; ++i) out[i * n + j] = UniformBits(Words(a, b, i), low, high);
  }
}

// The indices of the envs whose episode ended (terminated or truncated), in order;
// returns their number. Branch-free (which envs end is unpredictable); sixteen envs per
// instruction with AVX-512's compress.
size_t Compact(size_t envs, const bool* __restrict terminated, const bool* __restrict truncated,
               uint32_t* __restrict out) {
  size_t count = 0, e = 0;
#ifdef __AVX512F__
  const __m512i lanes = _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
  for (; e + 16 <= envs; e += 16) {
    __m128i a = _mm_loadu_si128(reinterpret_cast<const __m128i*>(terminated + e));
    __m128i b = _mm_loadu_si128(reinterpret_cast<const __m128i*>(truncated + e));
    __mmask16 ended = static_cast<__mmask16>(
        _mm_movemask_epi8(_mm_cmpgt_epi8(_mm_or_si128(a, b), _mm_setzero_si128())));
    __m512i index = _mm512_add_epi32(lanes, _mm512_set1_epi32(static_cast<int>(e)));
    _mm512_storeu_si512(out + count, _mm512_maskz_compress_epi32(ended, index));
    count += static_cast<size_t>(__builtin_popcount(ended));
  }
#endif
  for (; e < envs; ++e) {
    out[count] = static_cast<uint32_t>(e);
    count += static_cast<size_t>(terminated[e] | truncated[e]);
  }
  return count;
}

void Gather(size_t n, const uint32_t* __restrict index, const uint32_t* __restrict keys,
            const int32_t* __restrict drawn, uint32_t* __restrict k0, uint32_t* __restrict k1,
            uint32_t* __restrict count) {
  for (size_t j = 0; j < n; ++j) {
    const size_t e = index[j];
    k0[j] = keys[2 * e];
    k1[j] = keys[2 * e + 1];
    count[j] = static_cast<uint32_t>(drawn[e]);
  }
}

template <typename T>
void Copy(T* out, const T* in, size_t n) {
  if (out != in) std::memcpy(out, in, n * sizeof(T));
}

ffi::Error StepImpl(ffi::Buffer<ffi::F32> x, ffi::Buffer<ffi::F32> x_dot,
                    ffi::Buffer<ffi::F32> theta, ffi::Buffer<ffi::F32> theta_dot,
                    ffi::Buffer<ffi::S32> time, ffi::Buffer<ffi::F32> start_x,
                    ffi::Buffer<ffi::F32> start_x_dot, ffi::Buffer<ffi::F32> start_theta,
                    ffi::Buffer<ffi::F32> start_theta_dot, ffi::Buffer<ffi::PRED> start_used,
                    ffi::Buffer<ffi::S32> starts_drawn, ffi::Buffer<ffi::U32> keys,
                    ffi::Buffer<ffi::S32> action, ffi::Buffer<ffi::F32> params,
                    int64_t substeps, bool semi_implicit, int64_t max_steps, float start_low,
                    float start_high, int64_t /*instance*/, ffi::ResultBuffer<ffi::F32> obs,
                    ffi::ResultBuffer<ffi::F32> x_out, ffi::ResultBuffer<ffi::F32> x_dot_out,
                    ffi::ResultBuffer<ffi::F32> theta_out,
                    ffi::ResultBuffer<ffi::F32> theta_dot_out,
                    ffi::ResultBuffer<ffi::S32> time_out,
                    ffi::ResultBuffer<ffi::F32> start_x_out,
                    ffi::ResultBuffer<ffi::F32> start_x_dot_out,
                    ffi::ResultBuffer<ffi::F32> start_theta_out,
                    ffi::ResultBuffer<ffi::F32> start_theta_dot_out,
                    ffi::ResultBuffer<ffi::PRED> start_used_out,
                    ffi::ResultBuffer<ffi::S32> starts_drawn_out,
                    ffi::ResultBuffer<ffi::F32> reward, ffi::ResultBuffer<ffi::PRED> terminated,
                    ffi::ResultBuffer<ffi::PRED> truncated, ffi::ResultBuffer<ffi::F32> final_obs,
                    ffi::ResultBuffer<ffi::F32> sums) {
  const size_t envs = x.element_count();
  if (params.element_count() % kParams != 0 || keys.element_count() != 2 * envs) {
    return ffi::Error::InvalidArgument("rlcart cartpole_step: inconsistent buffer sizes");
  }
  const size_t groups = sums->element_count() / 2;  // 1, or one per vmapped batch element
  if (sums->element_count() % 2 != 0 || groups == 0 || envs % groups != 0) {
    return ffi::Error::InvalidArgument("rlcart cartpole_step: the sums do not tile the envs");
  }
  const size_t rows = params.element_count() / kParams;  // 1, or a divisor of envs
  if (rows == 0 || envs % rows != 0) {
    return ffi::Error::InvalidArgument("rlcart cartpole_step: parameters do not tile the envs");
  }
  const float* pd = params.typed_data();
  const int32_t* acts = action.typed_data();
  float* xo = x_out->typed_data();
  float* xdo = x_dot_out->typed_data();
  float* tho = theta_out->typed_data();
  float* thdo = theta_dot_out->typed_data();

  // 1. The transition of every env, its end and its observations (vectorised).
  const int32_t limit = static_cast<int32_t>(max_steps);
  float* o = obs->typed_data();
  auto run = [&](auto step_envs) {
    step_envs(pd, rows, envs, substeps, limit, acts, x.typed_data(), x_dot.typed_data(),
              theta.typed_data(), theta_dot.typed_data(), time.typed_data(), xo, xdo, tho, thdo,
              time_out->typed_data(), reward->typed_data(), terminated->typed_data(),
              truncated->typed_data(), o, final_obs->typed_data());
  };
  if (semi_implicit) {
    substeps == 1 ? run(StepEnvs<true, true>) : run(StepEnvs<true, false>);
  } else {
    substeps == 1 ? run(StepEnvs<false, true>) : run(StepEnvs<false, false>);
  }

  // 2. The reset of every env whose episode ended, as the JAX step does it: it takes its
  // buffered start, or, where that was taken already, its next start (drawn here, where
  // the JAX step refills the buffers of the whole batch), and marks the buffer taken. The
  // envs that reset are gathered first, so the draws run as one vectorised loop.
  const float* sx = start_x.typed_data();
  const float* sxd = start_x_dot.typed_data();
  const float* sth = start_theta.typed_data();
  const float* sthd = start_theta_dot.typed_data();
  Copy(start_x_out->typed_data(), sx, envs);  // no-ops where XLA aliased output and input
  Copy(start_x_dot_out->typed_data(), sxd, envs);
  Copy(start_theta_out->typed_data(), sth, envs);
  Copy(start_theta_dot_out->typed_data(), sthd, envs);
  bool* usedo = start_used_out->typed_data();
  int32_t* drawno = starts_drawn_out->typed_data();
  Copy(usedo, start_used.typed_data(), envs);
  Copy(drawno, starts_drawn.typed_data(), envs);
  const bool* termo = terminated->typed_data();
  const bool* trunco = truncated->typed_data();
  int32_t* to = time_out->typed_data();

  static thread_local Scratch scratch;
  scratch.Resize(envs);
  uint32_t* reset = scratch.reset.data();
  const size_t resets = Compact(envs, termo, trunco, reset);
  Gather(resets, reset, keys.typed_data(), drawno, scratch.k0.data(), scratch.k1.data(),
         scratch.count.data());
  float* take = scratch.take.data();  // [4, resets]: the start each reset takes
  DrawMany(resets, scratch.k0.data(), scratch.k1.data(), scratch.count.data(), start_low,
           start_high, take);
  // Each reset takes the start still in its buffer, or else the one just drawn (a select,
  // not a branch: which buffers are taken varies), into the state and the observation.
  for (size_t j = 0; j < resets; ++j) {
    const size_t e = reset[j];
    const bool fresh = usedo[e];
    const float s0 = fresh ? take[j] : sx[e];
    const float s1 = fresh ? take[resets + j] : sxd[e];
    const float s2 = fresh ? take[2 * resets + j] : sth[e];
    const float s3 = fresh ? take[3 * resets + j] : sthd[e];
    xo[e] = o[4 * e] = s0;
    xdo[e] = o[4 * e + 1] = s1;
    tho[e] = o[4 * e + 2] = s2;
    thdo[e] = o[4 * e + 3] = s3;
    to[e] = 0;
    drawno[e] += fresh ? 1 : 0;
    usedo[e] = true;
  }

  // 3. Per group of envs, the reward summed over its envs and the count of its episodes
  // that ended, for VecEnv.rollout's per-step sums (one write instead of XLA's reductions
  // over the batch). Every env's reward is 1 (step 1), so a group's sum is its env count;
  // the count is taken from the resets gathered above. Both are exact below 2**24 envs.
  float* so = sums->typed_data();
  const size_t per = envs / groups;
  // The resets are in env order, so each group's are one run of them, counted by its length
  // (adding 1 per reset to the count in memory made a chain of dependent float adds).
  for (size_t g = 0, j = 0; g < groups; ++g) {
    const size_t first = j, end = (g + 1) * per;
    while (j < resets && reset[j] < end) ++j;
    so[2 * g] = static_cast<float>(per);
    so[2 * g + 1] = static_cast<float>(j - first);
  }
  return ffi::Error::Success();
}

}  // namespace

XLA_FFI_DEFINE_HANDLER_SYMBOL(RlcartCartpoleStep, StepImpl,
                              ffi::Ffi::Bind()
                                  .Arg<ffi::Buffer<ffi::F32>>()  // x
                                  .Arg<ffi::Buffer<ffi::F32>>()  // x_dot
                                  .Arg<ffi::Buffer<ffi::F32>>()  // theta
                                  .Arg<ffi::Buffer<ffi::F32>>()  // theta_dot
                                  .Arg<ffi::Buffer<ffi::S32>>()  // time
                                  .Arg<ffi::Buffer<ffi::F32>>()  // start x
                                  .Arg<ffi::Buffer<ffi::F32>>()  // start x_dot
                                  .Arg<ffi::Buffer<ffi::F32>>()  // start theta
                                  .Arg<ffi::Buffer<ffi::F32>>()  // start theta_dot
                                  .Arg<ffi::Buffer<ffi::PRED>>()  // start_used
                                  .Arg<ffi::Buffer<ffi::S32>>()  // starts_drawn
                                  .Arg<ffi::Buffer<ffi::U32>>()  // start-stream key words
                                  .Arg<ffi::Buffer<ffi::S32>>()  // action
                                  .Arg<ffi::Buffer<ffi::F32>>()  // params [..., 10]
                                  .Attr<int64_t>("substeps")
                                  .Attr<bool>("semi_implicit")
                                  .Attr<int64_t>("max_steps")
                                  .Attr<float>("start_low")
                                  .Attr<float>("start_high")
                                  // which of the program's copies of this call this is
                                  // (unused here; see rlcart/native.py)
                                  .Attr<int64_t>("instance")
                                  .Ret<ffi::Buffer<ffi::F32>>()  // obs [envs, 4]
                                  .Ret<ffi::Buffer<ffi::F32>>()  // x
                                  .Ret<ffi::Buffer<ffi::F32>>()  // x_dot
                                  .Ret<ffi::Buffer<ffi::F32>>()  // theta
                                  .Ret<ffi::Buffer<ffi::F32>>()  // theta_dot
                                  .Ret<ffi::Buffer<ffi::S32>>()  // time
                                  .Ret<ffi::Buffer<ffi::F32>>()  // start x
                                  .Ret<ffi::Buffer<ffi::F32>>()  // start x_dot
                                  .Ret<ffi::Buffer<ffi::F32>>()  // start theta
                                  .Ret<ffi::Buffer<ffi::F32>>()  // start theta_dot
                                  .Ret<ffi::Buffer<ffi::PRED>>()  // start_used
                                  .Ret<ffi::Buffer<ffi::S32>>()  // starts_drawn
                                  .Ret<ffi::Buffer<ffi::F32>>()  // reward
                                  .Ret<ffi::Buffer<ffi::PRED>>()  // terminated
                                  .Ret<ffi::Buffer<ffi::PRED>>()  // truncated
                                  .Ret<ffi::Buffer<ffi::F32>>()  // final_obs [envs, 4]
                                  .Ret<ffi::Buffer<ffi::F32>>());  // sums [..., 2]
