/* A plain C reference for hrijax's soft-DTW value and gradient (Cuturi & Blondel 2017,
   Alg. 1 and 2, with the forward's softmin shares stored for the backward, as
   hrijax.soft_dtw._windowed does), used only by benchmarks/bench_native.py to see how
   far XLA's kernel is from native code on the same CPU. Not part of the library.

   B pairs sit in the innermost (vector) dimension and the matrix is swept row by row:
   z (n, d, B) and y (m, d, B) the series, w (m, B) the data samples' weights; val (B)
   and gz (n, d, B) the soft-DTW values and d val / d z; work holds
   2 n m B + 5 (m + 1) B floats. Squared Euclidean local cost w_j |z_i - y_j|^2. */
#include <math.h>
#include <stddef.h>

#define BIG 1e30f

void soft_dtw_value_grad(int n, int m, int d, int B, const float *restrict z,
                         const float *restrict y, const float *restrict w, float gamma,
                         float *restrict val, float *restrict gz, float *restrict work) {
  const float inv = 1.0f / gamma;
  float *SU = work, *SL = SU + (size_t)n * m * B; /* shares of the up and left predecessor */
  float *Ra = SL + (size_t)n * m * B, *Rb = Ra + (size_t)(m + 1) * B;
  float *Ea = Rb + (size_t)(m + 1) * B, *Eb = Ea + (size_t)(m + 1) * B;
  float *C = Eb + (size_t)(m + 1) * B;
  float *Rprev = Ra, *Rrow = Rb;
  for (int j = 0; j <= m; j++)
    for (int b = 0; b < B; b++) Rprev[j * B + b] = j == 0 ? 0.0f : BIG;
  for (int i = 0; i < n; i++) {
    for (int j = 0; j < m; j++) { /* the row's local costs */
      float *c = C + j * B;
      for (int b = 0; b < B; b++) c[b] = 0.0f;
      for (int k = 0; k < d; k++) {
        const float *zi = z + (i * d + k) * B, *yj = y + (j * d + k) * B;
        for (int b = 0; b < B; b++) c[b] += (zi[b] - yj[b]) * (zi[b] - yj[b]);
      }
      for (int b = 0; b < B; b++) c[b] *= w[j * B + b];
    }
    for (int b = 0; b < B; b++) Rrow[b] = BIG;
    for (int j = 0; j < m; j++) {
      float *su = SU + ((size_t)i * m + j) * B, *sl = SL + ((size_t)i * m + j) * B;
      const float *up = Rprev + (j + 1) * B, *dg = Rprev + j * B, *lf = Rrow + j * B;
      const float *c = C + j * B;
      float *out = Rrow + (j + 1) * B;
#pragma GCC ivdep
      for (int b = 0; b < B; b++) {
        float a = up[b], l = lf[b], g = dg[b];
        float lo = fminf(fminf(a, l), g);
        /* clamped: libmvec's expf takes a slow path for arguments that underflow */
        float ea = expf(fmaxf((lo - a) * inv, -80.0f));
        float el = expf(fmaxf((lo - l) * inv, -80.0f));
        float eg = expf(fmaxf((lo - g) * inv, -80.0f));
        float tot = ea + el + eg, r = 1.0f / tot;
        su[b] = ea * r;
        sl[b] = el * r;
        out[b] = fminf(c[b] + lo - gamma * logf(tot), BIG);
      }
    }
    float *t = Rprev;
    Rprev = Rrow;
    Rrow = t;
    for (int b = 0; b < B; b++) Rprev[b] = BIG;
  }
  for (int b = 0; b < B; b++) val[b] = Rprev[m * B + b];
  /* backward: E of row i from row i + 1 (E1) and the cell to the right (E0) */
  float *E1 = Ea, *E0 = Eb;
  for (int j = 0; j <= m; j++)
    for (int b = 0; b < B; b++) E1[j * B + b] = 0.0f;
  for (size_t x = 0; x < (size_t)n * d * B; x++) gz[x] = 0.0f;
  for (int i = n - 1; i >= 0; i--) {
    for (int b = 0; b < B; b++) E0[m * B + b] = 0.0f;
    for (int j = m - 1; j >= 0; j--) {
      float *e0 = E0 + j * B;
      const float *e0r = E0 + (j + 1) * B, *e1 = E1 + j * B, *e1r = E1 + (j + 1) * B;
      const float *sl = SL + ((size_t)i * m + j + 1) * B;
      if (i == n - 1 && j == m - 1) {
        for (int b = 0; b < B; b++) e0[b] = 1.0f;
      } else if (i == n - 1) {
        for (int b = 0; b < B; b++) e0[b] = e0r[b] * sl[b];
      } else if (j == m - 1) {
        const float *su = SU + ((size_t)(i + 1) * m + j) * B;
        for (int b = 0; b < B; b++) e0[b] = e1[b] * su[b];
      } else {
        const float *su = SU + ((size_t)(i + 1) * m + j) * B;
        const float *su2 = SU + ((size_t)(i + 1) * m + j + 1) * B;
        const float *sl2 = SL + ((size_t)(i + 1) * m + j + 1) * B;
#pragma GCC ivdep
        for (int b = 0; b < B; b++)
          e0[b] = e1[b] * su[b] + e0r[b] * sl[b] + e1r[b] * fmaxf(1.0f - su2[b] - sl2[b], 0.0f);
      }
    }
    for (int k = 0; k < d; k++) { /* gz[i] += sum_j 2 E_ij w_j (z_i - y_j) */
      float *g = gz + (i * d + k) * B;
      const float *zi = z + (i * d + k) * B;
      for (int j = 0; j < m; j++) {
        const float *yj = y + (j * d + k) * B, *e = E0 + j * B, *wj = w + j * B;
        for (int b = 0; b < B; b++) g[b] += 2.0f * e[b] * wj[b] * (zi[b] - yj[b]);
      }
    }
    float *t = E1;
    E1 = E0;
    E0 = t;
  }
}
