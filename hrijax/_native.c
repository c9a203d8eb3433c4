/* Soft-DTW from moving series to fixed data (Cuturi & Blondel 2017, Alg. 1 and 2) and
   the hard DTW (eq. 2.7, below) in plain C, as XLA FFI handlers: hrijax._native
   compiles it on first use and soft_dtw_to_data, dtw_to_data and dtw_paths_to_data
   (hrijax.soft_dtw._windowed) call it on CPUs, float32. The same
   recursion, costs and band as the XLA kernel there, swept the same way: anti-diagonal
   by anti-diagonal, each on only the rows its cells occupy, the rows in the vector
   lanes, the data reversed so that y[k - i] is contiguous in i. One pair at a time: its
   softmin shares (two floats a cell, packed by diagonal, n m + 2 K + 2 floats each)
   stay in the CPU's caches between the forward and the backward sweep.

   Per pair, in JAX's layout: z (n, d), y (m, d), w (m) the data samples' weights,
   gamma > 0, band the Sakoe-Chiba half-width (>= n + m: no band), metric 0 squared
   Euclidean, 1 Euclidean. Out: val; with the gradient also gz (n, d) = d val / d z and
   ed = <E, D> (for d val / d gamma = (val - ed) / gamma). */
#include <math.h>
#include <pthread.h>
#include <stdatomic.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "xla/ffi/api/c_api.h"

#define BIG 1e30f

#define INLINE static inline __attribute__((always_inline))

/* ||z_i - y_j||^2 over the d dimensions: zt (d, n), yk = the reversed data at
   diagonal k, (d, m) with row stride m, so y_{k-i} of dimension q is yk[q m + i]. With
   d a constant (the callers below), the loop unrolls inside the vectorized sweep. The
   order is XLA:CPU's for its sum of squares (hrijax.soft_dtw._windowed._sum_leading,
   contracted by LLVM): d1^2 first, then d0 and the rest each as a fused multiply-add,
   so that the hard DTW (compiled with -ffp-contract=fast and no fast-math) has the
   XLA loops' costs bit for bit. */
INLINE float sq_dist(const float *restrict zt, const float *restrict yk, int i, int d, int n, int m) {
#define DIFF(q) (zt[(size_t)(q) * n + i] - yk[(size_t)(q) * m + i])
  const float d0 = DIFF(0);
  if (d == 1) return d0 * d0;
  const float d1 = DIFF(1);
  float acc = d1 * d1;
  acc += d0 * d0;
#pragma GCC unroll 4
  for (int q = 2; q < d; q++) {
    const float dq = DIFF(q);
    acc += dq * dq;
  }
#undef DIFF
  return acc;
}

/* The sweep's inputs and start, shared by both kernels: z (n, d) as zt (d, n), y (m, d)
   reversed as yr (d, m), so y_{k-i} is contiguous in i; the diagonals k - 1 (P1) and
   k - 2 (P2) at index i + 1 (0: row -1), all outside but the virtual cell (-1, -1). */
INLINE void start_sweep(int n, int m, int d, const float *restrict z, const float *restrict y,
                        float *restrict zt, float *restrict yr, float *restrict P1,
                        float *restrict P2) {
  for (int i = 0; i < n; i++)
    for (int q = 0; q < d; q++) zt[(size_t)q * n + i] = z[(size_t)i * d + q];
  for (int j = 0; j < m; j++)
    for (int q = 0; q < d; q++) yr[(size_t)q * m + (m - 1 - j)] = y[(size_t)j * d + q];
  for (int i = 0; i <= n; i++) { P1[i] = BIG; P2[i] = BIG; }
  P2[0] = 0.0f;
}

/* ---- the XLA FFI handlers (jax.ffi.ffi_call), written against XLA's C API ----
   Arguments: z (..., B, n, d), y (..., B, m, d) float32 and, for the soft-DTW, w (...,
   B, m) and gamma (...) float32; band (...) int32 last, where ... are vmap's axes
   (broadcast). Results: val (..., B); with the soft-DTW's gradient also gz (..., B, n,
   d) and ed (..., B); with the hard DTW's paths also paths and lengths. */
static XLA_FFI_Error *fail(const XLA_FFI_Api *api, XLA_FFI_Error_Code code, const char *message) {
  XLA_FFI_Error_Create_Args args = {XLA_FFI_Error_Create_Args_STRUCT_SIZE, NULL, message, code};
  return api->XLA_FFI_Error_Create(&args);
}

/* The metadata query (answered here) and stages other than execution: 1 when the
   handler has nothing to do. */
static int not_executing(XLA_FFI_CallFrame *frame) {
  if (frame->extension_start != NULL && frame->extension_start->type == XLA_FFI_Extension_Metadata) {
    XLA_FFI_Metadata *meta = ((XLA_FFI_Metadata_Extension *)frame->extension_start)->metadata;
    meta->api_version.struct_size = XLA_FFI_Api_Version_STRUCT_SIZE;
    meta->api_version.extension_start = NULL;
    meta->api_version.major_version = XLA_FFI_API_MAJOR;
    meta->api_version.minor_version = XLA_FFI_API_MINOR;
    meta->traits = 0;
    meta->state_type_id.type_id = 0; /* no state */
    return 1;
  }
  return frame->stage != XLA_FFI_ExecutionStage_EXECUTE;
}

/* The kernels are compiled for d = 1, 2 and 4 (the loops over dimensions unrolled
   inside the vectorized loops over rows; the callers pad d = 3 to 4 and send d > 4 to
   XLA), each metric (0 squared Euclidean, 1 Euclidean) and mode (1: with the gradient
   or the paths): a pair's function switches on SPECIALIZATION over these. */
#define COMPILED_FOR(d) ((d) == 1 || (d) == 2 || (d) == 4)
#define SPECIALIZATION(d, metric, mode) ((d) * 4 + (metric) * 2 + (mode))
#define EACH_SPECIALIZATION(X) \
  X(1, 0, 0) X(1, 0, 1) X(1, 1, 0) X(1, 1, 1) \
  X(2, 0, 0) X(2, 0, 1) X(2, 1, 0) X(2, 1, 1) \
  X(4, 0, 0) X(4, 0, 1) X(4, 1, 0) X(4, 1, 1)

/* The call's shapes: P pairs in groups of `group` (a gamma and band each), n, m, d. */
typedef struct { long P, group; int n, m, d; } Shapes;

/* The metadata query, stages other than execution, arity and dtypes; the shapes of
   z, y (the first two arguments) and of the last one (the per-group scalars). Returns
   1 and sets *out (NULL: nothing to do) when the handler must return at once. */
static int prologue(XLA_FFI_CallFrame *frame, int n_args, int n_rets, Shapes *shapes,
                    XLA_FFI_Error **out) {
  *out = NULL;
  if (not_executing(frame)) return 1;
  const XLA_FFI_Api *api = frame->api;
  if (frame->args.size != n_args || frame->rets.size != n_rets) {
    *out = fail(api, XLA_FFI_Error_Code_INVALID_ARGUMENT, "hrijax DTW kernel: wrong arity");
    return 1;
  }
  XLA_FFI_Buffer **a = (XLA_FFI_Buffer **)frame->args.args;
  for (int k = 0; k < n_args; k++)
    if (frame->args.types[k] != XLA_FFI_ArgType_BUFFER ||
        a[k]->dtype != (k == n_args - 1 ? XLA_FFI_DataType_S32 : XLA_FFI_DataType_F32)) {
      *out = fail(api, XLA_FFI_Error_Code_INVALID_ARGUMENT,
                  "hrijax DTW kernel: float32 arguments and an int32 band expected");
      return 1;
    }
  const int64_t rank = a[0]->rank, *dims = a[0]->dims;
  if (rank < 3 || a[1]->rank != rank) {
    *out = fail(api, XLA_FFI_Error_Code_INVALID_ARGUMENT, "hrijax DTW kernel: z, y must be (..., B, n, d)");
    return 1;
  }
  long P = 1, groups = 1;
  for (int64_t k = 0; k < rank - 2; k++) P *= dims[k];
  for (int64_t k = 0; k < a[n_args - 1]->rank; k++) groups *= a[n_args - 1]->dims[k];
  shapes->n = (int)dims[rank - 2];
  shapes->d = (int)dims[rank - 1];
  shapes->m = (int)a[1]->dims[rank - 2];
  if (P == 0 || shapes->n == 0 || shapes->m == 0) return 1;
  if (!COMPILED_FOR(shapes->d)) {
    *out = fail(api, XLA_FFI_Error_Code_INVALID_ARGUMENT, "hrijax DTW kernel: d must be 1, 2 or 4");
    return 1;
  }
  if (groups < 1 || P % groups != 0) {
    *out = fail(api, XLA_FFI_Error_Code_INVALID_ARGUMENT, "hrijax DTW kernel: band must be (...)");
    return 1;
  }
  shapes->P = P;
  shapes->group = P / groups;
  return 0;
}

static XLA_FFI_Error *status(const XLA_FFI_Api *api, int rc) {
  if (rc != 0) return fail(api, XLA_FFI_Error_Code_RESOURCE_EXHAUSTED, "hrijax DTW kernel: out of memory");
  return NULL;
}

/* ---- a call's pairs shared out over XLA's intra-op thread pool ----
   The pool is the one XLA:CPU runs its own compute on. The calling thread and up to
   `threads - 1` tasks claim pairs one at a time, so every pair is computed as alone
   (the same bits however many threads run), and a task that starts late, or never
   while the caller works, takes none. The caller waits for the pairs that were
   claimed, never for a task to start; the job is freed by the last of the caller and
   the tasks to let go of it (a late task reads only the job, not the call's
   arguments, which live on the caller's stack until every pair is done). */
typedef void PairFn(const void *call, long p, float *buf);

typedef struct {
  long P;           /* pairs */
  size_t floats;    /* a worker's scratch */
  PairFn *run;      /* computes pair p of call */
  const void *call;
  atomic_long next; /* the next pair to claim */
  long done;        /* pairs finished (under mu) */
  int holders;      /* the caller and the tasks not yet finished (under mu) */
  pthread_mutex_t mu;
  pthread_cond_t cv;
} Job;

static void let_go(Job *j) {
  pthread_mutex_lock(&j->mu);
  const int last = --j->holders == 0;
  pthread_mutex_unlock(&j->mu);
  if (!last) return;
  pthread_mutex_destroy(&j->mu);
  pthread_cond_destroy(&j->cv);
  free(j);
}

/* Claim and compute pairs until none is left. */
static void work(Job *j, float *buf) {
  long p;
  while ((p = atomic_fetch_add(&j->next, 1)) < j->P) {
    j->run(j->call, p, buf);
    pthread_mutex_lock(&j->mu);
    if (++j->done == j->P) pthread_cond_broadcast(&j->cv);
    pthread_mutex_unlock(&j->mu);
  }
}

/* A pool task: it claims pairs only with its scratch in hand (else the caller, who
   has its own, is left to do them). */
static void task(void *data) {
  Job *j = data;
  float *buf = malloc(sizeof(float) * j->floats);
  if (buf != NULL) work(j, buf);
  free(buf);
  let_go(j);
}

static void drop(const XLA_FFI_Api *api, XLA_FFI_Error *err) {
  XLA_FFI_Error_Destroy_Args args = {XLA_FFI_Error_Destroy_Args_STRUCT_SIZE, NULL, err};
  api->XLA_FFI_Error_Destroy(&args);
}

/* The threads to use: XLA's intra-op pool's size, at most $HRIJAX_NATIVE_THREADS (1:
   the caller alone); 1 where the runtime has no pool. */
static long pool_threads(XLA_FFI_CallFrame *frame) {
  const XLA_FFI_Api *api = frame->api;
  /* both pool functions (NumThreads follows Schedule in the table) */
  if (api->struct_size < offsetof(XLA_FFI_Api, XLA_FFI_ThreadPool_NumThreads) + sizeof(void *))
    return 1;
  int64_t n = 1;
  XLA_FFI_ThreadPool_NumThreads_Args args = {XLA_FFI_ThreadPool_NumThreads_Args_STRUCT_SIZE,
                                             NULL, frame->ctx, &n};
  XLA_FFI_Error *err = api->XLA_FFI_ThreadPool_NumThreads(&args);
  if (err != NULL) {
    drop(api, err);
    return 1;
  }
  const char *cap = getenv("HRIJAX_NATIVE_THREADS");
  if (cap != NULL && atol(cap) >= 1 && atol(cap) < n) n = atol(cap);
  return n < 1 ? 1 : n;
}

/* below this many DP cells a call runs on the caller alone (a task's start and its
   scratch cost more than the cells) */
#define SHARE_CELLS 32768

/* run(call, p, scratch) for the P pairs of `pair_cells` cells each; -1: out of memory. */
static int share_pairs(XLA_FFI_CallFrame *frame, long P, double pair_cells, size_t floats,
                       PairFn *run, const void *call) {
  Job *j = calloc(1, sizeof(Job));
  float *buf = malloc(sizeof(float) * floats);
  if (j == NULL || buf == NULL) { free(j); free(buf); return -1; }
  j->P = P, j->floats = floats, j->run = run, j->call = call, j->holders = 1;
  atomic_init(&j->next, 0);
  pthread_mutex_init(&j->mu, NULL);
  pthread_cond_init(&j->cv, NULL);
  long threads = P >= 2 && P * pair_cells >= SHARE_CELLS ? pool_threads(frame) : 1;
  if (threads > P) threads = P;
  for (long t = 1; t < threads; t++) {
    pthread_mutex_lock(&j->mu);
    j->holders++; /* before the task can run and let go */
    pthread_mutex_unlock(&j->mu);
    XLA_FFI_ThreadPool_Schedule_Args args = {XLA_FFI_ThreadPool_Schedule_Args_STRUCT_SIZE, NULL,
                                             frame->ctx, task, j};
    XLA_FFI_Error *err = frame->api->XLA_FFI_ThreadPool_Schedule(&args);
    if (err != NULL) { /* no pool after all: this task will not run */
      drop(frame->api, err);
      let_go(j);
      break;
    }
  }
  work(j, buf);
  free(buf);
  pthread_mutex_lock(&j->mu);
  while (j->done < j->P) pthread_cond_wait(&j->cv, &j->mu);
  pthread_mutex_unlock(&j->mu);
  let_go(j);
  return 0;
}

/* HRIJAX_PART 1 or 2 compiles only the soft-DTW or the hard DTW half (the two are
   compiled in parallel and linked together); undefined, both. */
#if HRIJAX_PART != 2

INLINE void pair(int n, int m, int d, const float *restrict z, const float *restrict y,
                 const float *restrict w, float gamma, int band, int metric, int want_grad,
                 float *restrict val, float *restrict gz, float *restrict ed, float *restrict buf) {
  const int K = n + m - 1;
  const float inv = 1.0f / gamma;
  /* i - j <= up and j - i <= right: the band widened by the length difference */
  const int up = (n > m ? n - m : 0) + band, right = (m > n ? m - n : 0) + band;
  float *zt = buf, *yr = zt + (size_t)d * n, *wr = yr + (size_t)d * m;
  float *P0 = wr + m, *P1 = P0 + (n + 1), *P2 = P1 + (n + 1);
  float *SU = P2 + (n + 1), *SL = SU + ((size_t)n * m + 2 * (size_t)K + 2);
  start_sweep(n, m, d, z, y, zt, yr, P1, P2); /* P0: the new diagonal */
  for (int j = 0; j < m; j++) wr[m - 1 - j] = w[j];
  size_t base = 0; /* diagonal k's shares: slots 0 and len + 1 hold 0 */
  for (int k = 0; k < K; k++) {
    const int lo = k - m + 1 > 0 ? k - m + 1 : 0, hi = k < n - 1 ? k : n - 1, len = hi - lo + 1;
    const float *wk = wr + (m - 1 - k), *yk = yr + (m - 1 - k);
    float *su = SU + base + 1 - lo, *sl = SL + base + 1 - lo;
    P0[lo] = BIG; /* row lo - 1 on this diagonal: outside */
#pragma GCC ivdep
    for (int i = lo; i <= hi; i++) {
      const float a = P1[i], l = P1[i + 1], g = P2[i]; /* up, left, diagonal predecessors */
      const float least = fminf(fminf(a, l), g);
      const float ea = expf(fmaxf((least - a) * inv, -80.f));
      const float el = expf(fmaxf((least - l) * inv, -80.f));
      const float eg = expf(fmaxf((least - g) * inv, -80.f));
      const float tot = ea + el + eg, r = 1.0f / tot; /* tot >= 1 */
      const float sq = sq_dist(zt, yk, i, d, n, m);
      const float local = metric == 1 ? sqrtf(sq) : sq;
      const int inside = (2 * i - k <= up) & (k - 2 * i <= right);
      const float cost = inside ? wk[i] * local : BIG;
      if (want_grad) { su[i] = ea * r; sl[i] = el * r; }
      P0[i + 1] = fminf(cost + least - gamma * logf(tot), BIG);
    }
    if (want_grad) { su[lo - 1] = 0.f; sl[lo - 1] = 0.f; su[hi + 1] = 0.f; sl[hi + 1] = 0.f; }
    if (hi + 2 <= n) P0[hi + 2] = BIG; /* row hi + 1: outside */
    base += (size_t)len + 2;
    float *t = P2; P2 = P1; P1 = P0; P0 = t;
  }
  *val = P1[n]; /* cell (n - 1, m - 1) */
  if (!want_grad) return;
  /* backward: E of diagonals k (E0), k + 1 (E1), k + 2 (E2) at index i (n: a pad of 0).
     A successor outside its diagonal's rows has E = 0 there (each diagonal's E is set
     on one row either side of its own), and its share slot holds 0, not garbage (the
     slots around each diagonal, and two after the last one for diagonal K), so every
     such term vanishes and the sweep needs no conditions. */
  SU[base] = SU[base + 1] = SL[base] = SL[base + 1] = 0.f;
  float *E0 = P0, *E1 = P1, *E2 = P2, *G = SL + ((size_t)n * m + 2 * (size_t)K + 2);
  for (int i = 0; i <= n; i++) { E0[i] = 0.f; E1[i] = 0.f; E2[i] = 0.f; }
  memset(G, 0, sizeof(float) * (size_t)d * n);
  float dot = 0.f;
  size_t start1 = base, start2 = base; /* where diagonals k + 1 and k + 2 start */
  for (int k = K - 1; k >= 0; k--) {
    const int lo = k - m + 1 > 0 ? k - m + 1 : 0, hi = k < n - 1 ? k : n - 1, len = hi - lo + 1;
    const int lo1 = k + 2 - m > 0 ? k + 2 - m : 0, lo2 = k + 3 - m > 0 ? k + 3 - m : 0;
    const int last = k == K - 1; /* the one cell (n - 1, m - 1): E = 1 */
    start2 = start1;
    start1 = base;
    base -= (size_t)len + 2;
    const float *wk = wr + (m - 1 - k), *yk = yr + (m - 1 - k);
    const float *su1 = SU + start1 + 1 - lo1, *sl1 = SL + start1 + 1 - lo1;
    const float *su2 = SU + start2 + 1 - lo2, *sl2 = SL + start2 + 1 - lo2;
    float part = 0.f; /* <E, D> on this diagonal */
#pragma GCC ivdep
    for (int i = lo; i <= hi; i++) {
      const float wd = fmaxf(1.f - su2[i + 1] - sl2[i + 1], 0.f);
      const int inside = (2 * i - k <= up) & (k - 2 * i <= right);
      const float e = last ? 1.f : E1[i + 1] * su1[i + 1] + E1[i] * sl1[i] + E2[i + 1] * wd;
      const float ew = inside ? e * wk[i] : 0.f;
      E0[i] = inside ? e : 0.f;
      /* the local cost again, and each cell's scale of z_i - y_j in the gradient */
      const float sq = sq_dist(zt, yk, i, d, n, m);
      float scale;
      if (metric == 1) {
        const float root = sqrtf(sq);
        part += ew * root;
        scale = sq > 0.f ? ew / root : 0.f;
      } else {
        part += ew * sq;
        scale = 2.f * ew;
      }
#pragma GCC unroll 4
      for (int q = 0; q < d; q++)
        G[(size_t)q * n + i] += scale * (zt[(size_t)q * n + i] - yk[(size_t)q * m + i]);
    }
    if (lo >= 1) E0[lo - 1] = 0.f;
    E0[hi + 1] = 0.f;
    dot += part;
    float *t = E2; E2 = E1; E1 = E0; E0 = t;
  }
  for (int i = 0; i < n; i++)
    for (int q = 0; q < d; q++) gz[(size_t)i * d + q] = G[(size_t)q * n + i];
  *ed = dot;
}

/* One call's arguments: P pairs in groups of `group` (a gamma and band each). */
typedef struct {
  long group;
  int n, m, d, metric, want_grad;
  const float *z, *y, *w, *gamma;
  const int *band;
  float *val, *gz, *ed;
} SoftCall;

/* pair p of the call, in its specialization */
static void soft_pair(const void *call, long p, float *buf) {
  const SoftCall *c = call;
  const int n = c->n, m = c->m;
  const size_t zo = (size_t)p * n * c->d, yo = (size_t)p * m * c->d;
  const float *w = c->w + (size_t)p * m, gamma = c->gamma[p / c->group];
  const int band = c->band[p / c->group];
  float *gz = c->want_grad ? c->gz + zo : NULL, *ed = c->want_grad ? c->ed + p : NULL;
  switch (SPECIALIZATION(c->d, c->metric, c->want_grad)) {
#define CASE(D, M, G)                                                                      \
  case SPECIALIZATION(D, M, G):                                                            \
    pair(n, m, D, c->z + zo, c->y + yo, w, gamma, band, M, G, c->val + p, gz, ed, buf);    \
    break;
    EACH_SPECIALIZATION(CASE)
#undef CASE
  }
}

/* soft-DTW: z, y, w, gamma, band -> val [, gz, ed] */
INLINE XLA_FFI_Error *handle(XLA_FFI_CallFrame *frame, int metric, int want_grad) {
  Shapes sh;
  XLA_FFI_Error *err;
  if (prologue(frame, 5, want_grad ? 3 : 1, &sh, &err)) return err;
  XLA_FFI_Buffer **a = (XLA_FFI_Buffer **)frame->args.args, **r = (XLA_FFI_Buffer **)frame->rets.rets;
  const SoftCall call = {sh.group, sh.n, sh.m, sh.d, metric, want_grad,
                         a[0]->data, a[1]->data, a[2]->data, a[3]->data, a[4]->data,
                         r[0]->data, want_grad ? r[1]->data : NULL, want_grad ? r[2]->data : NULL};
  const size_t n = sh.n, m = sh.m, d = sh.d, K = n + m - 1;
  const size_t floats = d * n + d * m + m + 3 * (n + 1) +
                        (want_grad ? 2 * (n * m + 2 * K + 2) + d * n : 0); /* as pair() */
  return status(frame->api, share_pairs(frame, sh.P, (double)n * m, floats, soft_pair, &call));
}

XLA_FFI_Error *hrijax_soft_dtw_value_sqeuclidean(XLA_FFI_CallFrame *f) { return handle(f, 0, 0); }
XLA_FFI_Error *hrijax_soft_dtw_value_euclidean(XLA_FFI_CallFrame *f) { return handle(f, 1, 0); }
XLA_FFI_Error *hrijax_soft_dtw_grad_sqeuclidean(XLA_FFI_CallFrame *f) { return handle(f, 0, 1); }
XLA_FFI_Error *hrijax_soft_dtw_grad_euclidean(XLA_FFI_CallFrame *f) { return handle(f, 1, 1); }

#endif
#if HRIJAX_PART != 1

/* ---- hard DTW (eq. 2.7): the min-plus recursion on the same sweep ----
   Compiled without -ffast-math (HRIJAX_PART 2 has its own flags): correctly rounded
   sqrt, no contraction of the squared distance's sums into FMAs, so the costs, the
   values and the argmin of every cell are bit for bit those of the XLA loops.
   Per pair: z (n, d), y (m, d), band, metric; out val and, with want_paths, the optimal
   path in hrijax.soft_dtw.dtw's format: path (K, 2) rows from (0, 0), -1 after length.
   Each cell keeps its cheapest predecessor (0 the diagonal, 1 up, 2 left; ties in that
   order, as hrijax.soft_dtw._engine.backtrack); moves (K, n) bytes in buf. */
INLINE void hard_pair(int n, int m, int d, const float *restrict z, const float *restrict y,
                      int band, int metric, int want_paths, float *restrict val,
                      int *restrict path, int *restrict length, float *restrict buf) {
  const int K = n + m - 1;
  const int up = (n > m ? n - m : 0) + band, right = (m > n ? m - n : 0) + band;
  float *zt = buf, *yr = zt + (size_t)d * n;
  float *P0 = yr + (size_t)d * m, *P1 = P0 + (n + 1), *P2 = P1 + (n + 1);
  unsigned char *moves = (unsigned char *)(P2 + (n + 1));
  start_sweep(n, m, d, z, y, zt, yr, P1, P2);
  for (int k = 0; k < K; k++) {
    const int lo = k - m + 1 > 0 ? k - m + 1 : 0, hi = k < n - 1 ? k : n - 1;
    const float *yk = yr + (m - 1 - k);
    unsigned char *mv = moves + (size_t)k * n;
    P0[lo] = BIG;
#pragma GCC ivdep
    for (int i = lo; i <= hi; i++) {
      const float a = P1[i], l = P1[i + 1], g = P2[i]; /* up, left, diagonal */
      const float up_left = a < l ? a : l; /* as jnp.minimum: no fast-math here */
      const float sq = sq_dist(zt, yk, i, d, n, m);
      const float local = metric == 1 ? sqrtf(sq) : sq;
      const int inside = (2 * i - k <= up) & (k - 2 * i <= right);
      const float cost = inside ? local : BIG;
      const float best = up_left < g ? up_left : g, total = cost + best;
      P0[i + 1] = total < BIG ? total : BIG;
      if (want_paths) mv[i] = g <= up_left ? 0 : (a <= l ? 1 : 2);
    }
    if (hi + 2 <= n) P0[hi + 2] = BIG;
    float *t = P2; P2 = P1; P1 = P0; P0 = t;
  }
  *val = P1[n];
  if (!want_paths) return;
  int i = n - 1, j = m - 1, steps = 0;
  for (;;) { /* from the last cell back to (0, 0), written from the end, then moved up */
    path[2 * (K - 1 - steps)] = i;
    path[2 * (K - 1 - steps) + 1] = j;
    steps++;
    if (i == 0 && j == 0) break;
    const unsigned char move = moves[(size_t)(i + j) * n + i];
    i -= move != 2;
    j -= move != 1;
  }
  memmove(path, path + 2 * (K - steps), sizeof(int) * 2 * (size_t)steps);
  for (int s = 2 * steps; s < 2 * K; s++) path[s] = -1;
  *length = steps;
}

typedef struct {
  long group;
  int n, m, d, metric, want_paths;
  const float *z, *y;
  const int *band;
  float *val;
  int *paths, *lengths;
} HardCall;

/* pair p of the call, in its specialization */
static void hard_pair_of(const void *call, long p, float *buf) {
  const HardCall *c = call;
  const int n = c->n, m = c->m;
  const size_t K = (size_t)n + m - 1, zo = (size_t)p * n * c->d, yo = (size_t)p * m * c->d;
  const int band = c->band[p / c->group];
  int *path = c->want_paths ? c->paths + (size_t)p * K * 2 : NULL;
  int *length = c->want_paths ? c->lengths + p : NULL;
  switch (SPECIALIZATION(c->d, c->metric, c->want_paths)) {
#define CASE(D, M, G)                                                                          \
  case SPECIALIZATION(D, M, G):                                                                \
    hard_pair(n, m, D, c->z + zo, c->y + yo, band, M, G, c->val + p, path, length, buf);       \
    break;
    EACH_SPECIALIZATION(CASE)
#undef CASE
  }
}

/* hard DTW: z, y, band -> val [, paths (..., B, K, 2), lengths (..., B)] int32 */
INLINE XLA_FFI_Error *handle_hard(XLA_FFI_CallFrame *frame, int metric, int want_paths) {
  Shapes sh;
  XLA_FFI_Error *err;
  if (prologue(frame, 3, want_paths ? 3 : 1, &sh, &err)) return err;
  XLA_FFI_Buffer **a = (XLA_FFI_Buffer **)frame->args.args, **r = (XLA_FFI_Buffer **)frame->rets.rets;
  const HardCall call = {sh.group, sh.n, sh.m, sh.d, metric, want_paths,
                         a[0]->data, a[1]->data, a[2]->data, r[0]->data,
                         want_paths ? r[1]->data : NULL, want_paths ? r[2]->data : NULL};
  const size_t n = sh.n, m = sh.m, d = sh.d, K = n + m - 1;
  const size_t floats = d * n + d * m + 3 * (n + 1) + (want_paths ? (K * n + 3) / 4 : 0);
  return status(frame->api, share_pairs(frame, sh.P, (double)n * m, floats, hard_pair_of, &call));
}

XLA_FFI_Error *hrijax_dtw_value_sqeuclidean(XLA_FFI_CallFrame *f) { return handle_hard(f, 0, 0); }
XLA_FFI_Error *hrijax_dtw_value_euclidean(XLA_FFI_CallFrame *f) { return handle_hard(f, 1, 0); }
XLA_FFI_Error *hrijax_dtw_paths_sqeuclidean(XLA_FFI_CallFrame *f) { return handle_hard(f, 0, 1); }
XLA_FFI_Error *hrijax_dtw_paths_euclidean(XLA_FFI_CallFrame *f) { return handle_hard(f, 1, 1); }

/* ---- PCHIP fill of rows (hrijax.series._pchip_column, in the same operations) ----
   Each row (T,) at integer times, NaN = missing: the known samples kept, an interior
   gap the Hermite cubic through its two known neighbours with scipy's
   PchipInterpolator's (Fritsch-Carlson) slopes, a leading or trailing gap held at the
   nearest known value; a row with no known sample comes out 0 and one with a single
   known sample constant. The XLA version's many gathers compiled into dozens of
   kernels for every call site (2-3 s of a chapter 2 grid program); this is one. */
INLINE float sgn(float x) { return (float)((x > 0.0f) - (x < 0.0f)); }

INLINE float pchip_slope(float h0, float h1, float d0, float d1) { /* _pchip_slopes */
  const float w1 = 2 * h1 + h0, w2 = h1 + 2 * h0;
  const int same = (sgn(d0) == sgn(d1)) & (d0 != 0.0f) & (d1 != 0.0f);
  return same ? (w1 + w2) / (w1 / d0 + w2 / d1) : 0.0f;
}

INLINE float pchip_edge(float h0, float h1, float d0, float d1) { /* _pchip_edge */
  float d = ((2 * h0 + h1) * d0 - h0 * d1) / (h0 + h1);
  if (sgn(d) != sgn(d0)) d = 0.0f;
  if (sgn(d0) != sgn(d1) && fabsf(d) > fabsf(3 * d0)) d = 3 * d0;
  return d;
}

static void pchip_row(int T, const float *restrict y, float *restrict out, int *restrict at,
                      float *restrict slope) {
  int nk = 0; /* the known indices, in order */
  for (int t = 0; t < T; t++)
    if (y[t] == y[t]) at[nk++] = t;
  if (nk == 0) {
    for (int t = 0; t < T; t++) out[t] = 0.0f;
    return;
  }
  for (int k = 0; k < nk; k++) {
    float s = 0.0f;
    if (nk >= 2) {
      const int t = at[k];
      if (k > 0 && k < nk - 1) {
        const float hp = (float)(t - at[k - 1]), hn = (float)(at[k + 1] - t);
        const float dp = (y[t] - y[at[k - 1]]) / hp, dn = (y[at[k + 1]] - y[t]) / hn;
        s = pchip_slope(hp, hn, dp, dn);
      } else if (k == 0) { /* the first knot: (k, kn, knn) */
        const float hn = (float)(at[1] - t), dn = (y[at[1]] - y[t]) / hn;
        if (nk >= 3) {
          const float h_nn = (float)(at[2] - at[1]), d_nn = (y[at[2]] - y[at[1]]) / h_nn;
          s = pchip_edge(hn, h_nn, dn, d_nn);
        } else {
          s = dn;
        }
      } else { /* the last knot: (kpp, kp, k) */
        const float hp = (float)(t - at[k - 1]), dp = (y[t] - y[at[k - 1]]) / hp;
        if (nk >= 3) {
          const float h_pp = (float)(at[k - 1] - at[k - 2]);
          const float d_pp = (y[at[k - 1]] - y[at[k - 2]]) / h_pp;
          s = pchip_edge(hp, h_pp, dp, d_pp);
        } else {
          s = dp;
        }
      }
    }
    slope[k] = s;
  }
  int k = 0; /* at[k] is the next known index at or after t */
  for (int t = 0; t < T; t++) {
    while (k < nk && at[k] < t) k++;
    if (k < nk && at[k] == t) {
      out[t] = y[t];
    } else if (k == 0) {
      out[t] = y[at[0]];
    } else if (k == nk) {
      out[t] = y[at[nk - 1]];
    } else {
      const int a = at[k - 1], b = at[k];
      const float h = (float)(b - a), s = (float)(t - a) / h;
      const float ma = slope[k - 1], mb = slope[k], u = 1 - s;
      const float h00 = (1 + 2 * s) * (u * u), h10 = s * (u * u);
      const float h01 = (s * s) * (3 - 2 * s), h11 = (s * s) * (s - 1);
      out[t] = h00 * y[a] + h10 * h * ma + h01 * y[b] + h11 * h * mb;
    }
  }
}

/* rows x (..., T) float32 -> filled (..., T) float32 */
XLA_FFI_Error *hrijax_pchip_fill(XLA_FFI_CallFrame *frame) {
  if (not_executing(frame)) return NULL;
  const XLA_FFI_Api *api = frame->api;
  XLA_FFI_Buffer **a = (XLA_FFI_Buffer **)frame->args.args, **r = (XLA_FFI_Buffer **)frame->rets.rets;
  if (frame->args.size != 1 || frame->rets.size != 1 || frame->args.types[0] != XLA_FFI_ArgType_BUFFER ||
      a[0]->dtype != XLA_FFI_DataType_F32 || a[0]->rank < 1)
    return fail(api, XLA_FFI_Error_Code_INVALID_ARGUMENT, "hrijax PCHIP kernel: one float32 (..., T) expected");
  const int T = (int)a[0]->dims[a[0]->rank - 1];
  long rows = 1;
  for (int64_t k = 0; k < a[0]->rank - 1; k++) rows *= a[0]->dims[k];
  if (rows == 0 || T == 0) return NULL;
  int *at = malloc(sizeof(int) * (size_t)T);
  float *slope = malloc(sizeof(float) * (size_t)T);
  if (at == NULL || slope == NULL) {
    free(at);
    free(slope);
    return status(api, -1);
  }
  const float *x = a[0]->data;
  float *out = r[0]->data;
  for (long p = 0; p < rows; p++) pchip_row(T, x + (size_t)p * T, out + (size_t)p * T, at, slope);
  free(at);
  free(slope);
  return NULL;
}

/* Threefry-2x32 (Salmon et al. 2011, 20 rounds), the hash under jax.random's default
   PRNG, as JAX's lowering computes it (jax._src.random.threefry2x32): the keys k1, k2
   and the counts x1, x2, all uint32 of one shape (broadcast by the caller), hashed
   element by element into y1, y2. Integer arithmetic only: the same bits as XLA's
   loop. hrijax._threefry lowers jax.random's threefry2x32 primitive to this call on
   CPUs, where XLA compiled its rounds anew in every program that draws. */
#define ROTL32(v, r) (((v) << (r)) | ((v) >> (32 - (r))))
#define MIX(r)                                                                 \
  do {                                                                         \
    a += b;                                                                    \
    b = ROTL32(b, r) ^ a;                                                      \
  } while (0)
#define INJECT(ka, kb, s)                                                      \
  do {                                                                         \
    a += (ka);                                                                 \
    b += (kb) + (uint32_t)(s);                                                 \
  } while (0)

static void threefry2x32(long n, const uint32_t *restrict k1, const uint32_t *restrict k2,
                         const uint32_t *restrict x1, const uint32_t *restrict x2,
                         uint32_t *restrict y1, uint32_t *restrict y2) {
  for (long e = 0; e < n; e++) {
    const uint32_t ks0 = k1[e], ks1 = k2[e], ks2 = ks0 ^ ks1 ^ 0x1BD11BDAu;
    uint32_t a = x1[e] + ks0, b = x2[e] + ks1;
    MIX(13); MIX(15); MIX(26); MIX(6);
    INJECT(ks1, ks2, 1);
    MIX(17); MIX(29); MIX(16); MIX(24);
    INJECT(ks2, ks0, 2);
    MIX(13); MIX(15); MIX(26); MIX(6);
    INJECT(ks0, ks1, 3);
    MIX(17); MIX(29); MIX(16); MIX(24);
    INJECT(ks1, ks2, 4);
    MIX(13); MIX(15); MIX(26); MIX(6);
    INJECT(ks2, ks0, 5);
    y1[e] = a;
    y2[e] = b;
  }
}

/* k1, k2, x1, x2 (...) uint32 -> y1, y2 (...) uint32 */
XLA_FFI_Error *hrijax_threefry2x32(XLA_FFI_CallFrame *frame) {
  if (not_executing(frame)) return NULL;
  const XLA_FFI_Api *api = frame->api;
  XLA_FFI_Buffer **a = (XLA_FFI_Buffer **)frame->args.args, **r = (XLA_FFI_Buffer **)frame->rets.rets;
  if (frame->args.size != 4 || frame->rets.size != 2)
    return fail(api, XLA_FFI_Error_Code_INVALID_ARGUMENT, "hrijax threefry kernel: 4 arguments, 2 results");
  long n = 1;
  for (int64_t k = 0; k < r[0]->rank; k++) n *= r[0]->dims[k];
  for (int k = 0; k < 4; k++) {
    long size = 1;
    for (int64_t q = 0; q < a[k]->rank; q++) size *= a[k]->dims[q];
    if (frame->args.types[k] != XLA_FFI_ArgType_BUFFER || a[k]->dtype != XLA_FFI_DataType_U32 || size != n)
      return fail(api, XLA_FFI_Error_Code_INVALID_ARGUMENT,
                  "hrijax threefry kernel: four uint32 arguments of the results' shape expected");
  }
  threefry2x32(n, a[0]->data, a[1]->data, a[2]->data, a[3]->data, r[0]->data, r[1]->data);
  return NULL;
}

#endif
