/* The same soft-DTW value and gradient as soft_dtw_ref.c, swept by anti-diagonals as
   hrijax.soft_dtw._windowed sweeps them: the rows of a diagonal in the vector lanes
   (each diagonal only on the rows its cells occupy), the pairs one after the other
   inside each diagonal, the data reversed so y[k - i] is contiguous in i. Used only by
   benchmarks/bench_native.py. Arrays as JAX lays them out: z (B, n, d), y (B, m, d),
   w (B, m); val (B), gz (B, n, d). work: zero-filled before the first call (the shares
   and E stay 0 outside each diagonal's rows, so the backward needs no conditions),
   2 (K + 2) B n + B m d + B m + 3 B (n + 1) + 2 B d n floats, K = n + m - 1. */
#include <math.h>
#include <stddef.h>
#include <string.h>
#define BIG 1e30f
void soft_dtw_value_grad_diagonals(int n, int m, int d, int B, const float *restrict z, const float *restrict y,
               const float *restrict w, float gamma, float *restrict val, float *restrict gz,
               float *restrict work) {
  const int K = n + m - 1;
  const float inv = 1.0f / gamma;
  float *SU = work, *SL = SU + (size_t)(K + 2) * B * n;
  float *yr = SL + (size_t)(K + 2) * B * n, *wr = yr + (size_t)B * m * d;
  float *P0 = wr + (size_t)B * m, *P1 = P0 + (size_t)B * (n + 1), *P2 = P1 + (size_t)B * (n + 1);
  float *zt = P2 + (size_t)B * (n + 1), *gt = zt + (size_t)B * d * n;
  /* P: diagonals k (new), k-1, k-2, index i+1 (0 = row -1) */
  for (int b = 0; b < B; b++)
    for (int j = 0; j < m; j++) {
      wr[b * m + (m - 1 - j)] = w[b * m + j];
      for (int k = 0; k < d; k++) yr[((size_t)b * d + k) * m + (m - 1 - j)] = y[((size_t)b * m + j) * d + k];
    }
  for (int b = 0; b < B; b++) for (int i = 0; i < n; i++) for (int k = 0; k < d; k++) zt[((size_t)b * d + k) * n + i] = z[((size_t)b * n + i) * d + k];
  for (size_t x = 0; x < (size_t)B * (n + 1); x++) { P1[x] = BIG; P2[x] = BIG; }
  for (int b = 0; b < B; b++) P2[b * (n + 1)] = 0.0f; /* the virtual cell (-1, -1) */
  for (int k = 0; k < K; k++) {
    int lo = k - m + 1 > 0 ? k - m + 1 : 0, hi = k < n - 1 ? k : n - 1;
    for (int b = 0; b < B; b++) {
      float *p0 = P0 + b * (n + 1), *p1 = P1 + b * (n + 1), *p2 = P2 + b * (n + 1);
      float *su = SU + ((size_t)k * B + b) * n, *sl = SL + ((size_t)k * B + b) * n;
      const float *wk = wr + b * m + (m - 1 - k);
      p0[lo] = BIG; /* row lo-1 on this diagonal: outside */
      float c[hi - lo + 1];
      for (int i = lo; i <= hi; i++) c[i - lo] = 0.0f;
      for (int q = 0; q < d; q++) {
        const float *zq = zt + ((size_t)b * d + q) * n, *yq = yr + ((size_t)b * d + q) * m + (m - 1 - k);
        for (int i = lo; i <= hi; i++) { float df = zq[i] - yq[i]; c[i - lo] += df * df; }
      }
#pragma GCC ivdep
      for (int i = lo; i <= hi; i++) {
        float a = p1[i], l = p1[i + 1], g = p2[i]; /* up (i-1, j), left (i, j-1), diag (i-1, j-1) */
        float lo3 = fminf(fminf(a, l), g);
        float ea = expf(fmaxf((lo3 - a) * inv, -80.f)), el = expf(fmaxf((lo3 - l) * inv, -80.f)), eg = expf(fmaxf((lo3 - g) * inv, -80.f));
        float tot = ea + el + eg, r = 1.0f / tot;
        su[i] = ea * r; sl[i] = el * r;
        p0[i + 1] = fminf(wk[i] * c[i - lo] + lo3 - gamma * logf(tot), BIG);
      }
      if (hi + 2 <= n) p0[hi + 2] = BIG; /* row hi+1: outside */
    }
    float *t = P2; P2 = P1; P1 = P0; P0 = t;
  }
  for (int b = 0; b < B; b++) val[b] = P1[b * (n + 1) + n];
  /* backward: E diagonals k+1 (E1) and k+2 (E2), index i (n = pad 0) */
  float *E0 = P0, *E1 = P1, *E2 = P2;
  for (size_t x = 0; x < (size_t)B * (n + 1); x++) { E1[x] = 0.f; E2[x] = 0.f; E0[x] = 0.f; }
  memset(gt, 0, sizeof(float) * B * d * n);
  for (int k = K - 1; k >= 0; k--) {
    int lo = k - m + 1 > 0 ? k - m + 1 : 0, hi = k < n - 1 ? k : n - 1;
    for (int b = 0; b < B; b++) {
      float *e0 = E0 + b * (n + 1), *e1 = E1 + b * (n + 1), *e2 = E2 + b * (n + 1);
      const float *su1 = SU + ((size_t)(k + 1) * B + b) * n, *sl1 = SL + ((size_t)(k + 1) * B + b) * n;
      const float *su2 = SU + ((size_t)(k + 2) * B + b) * n, *sl2 = SL + ((size_t)(k + 2) * B + b) * n;
      const float *wk = wr + b * m + (m - 1 - k);
      if (k == K - 1) { e0[n - 1] = 1.0f; }
      else {
        /* shares and E are 0 outside each diagonal's rows (never written / zeroed), so no
           conditions: every successor term vanishes where the successor is outside */
#pragma GCC ivdep
        for (int i = lo; i <= hi; i++)
          e0[i] = e1[i + 1] * su1[i + 1] + e1[i] * sl1[i] + e2[i + 1] * fmaxf(1.f - su2[i + 1] - sl2[i + 1], 0.f);
      }
      if (lo >= 1) e0[lo - 1] = 0.f;
      e0[hi + 1] = 0.f;
      for (int q = 0; q < d; q++) {
        const float *zq = zt + ((size_t)b * d + q) * n, *yq = yr + ((size_t)b * d + q) * m + (m - 1 - k);
        float *g = gt + ((size_t)b * d + q) * n;
        for (int i = lo; i <= hi; i++) g[i] += 2.f * e0[i] * wk[i] * (zq[i] - yq[i]);
      }
    }
    float *t = E2; E2 = E1; E1 = E0; E0 = t;
  }
  for (int b = 0; b < B; b++) for (int i = 0; i < n; i++) for (int q = 0; q < d; q++) gz[((size_t)b * n + i) * d + q] = gt[((size_t)b * d + q) * n + i];
}
