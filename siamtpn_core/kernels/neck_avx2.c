/* The TReFPN neck in fp32 on one core with AVX2 and FMA, one C call per frame.
 *
 * OpenVINO runs this neck as ~150 separate nodes, each reading its input from and writing its output to
 * memory. Here a block's keys and values are computed first (they come from at most a few hundred
 * tokens); then the query tokens go through the rest of the block in chunks of CHUNK rows: query
 * projection, attention over every head, output projection and residual, LayerNorm, MLP and residual,
 * so a chunk's intermediates (the 4x wider MLP hidden layer among them) never leave L1/L2.
 *
 * Every product runs the same register-blocked micro-kernel: a 6 x 16 block of the result in twelve
 * ymm accumulators, one broadcast of A and two loads of W per six pairs of FMAs. Weights come
 * pre-packed by the Python side in 16-column panels, [out/16][in][16] floats, so a panel is read
 * sequentially. exp and erf (for GELU) are accurate to a few fp32 rounding steps, so results differ
 * from torch's by summation order only.
 *
 * Layouts: tokens row-major (token, channel). Workspace rows are padded to multiples of 6; padded rows
 * hold finite values (the workspace starts zeroed) and are never read as results.
 */
#include <immintrin.h>
#include <math.h>
#include <stddef.h>
#include <string.h>

#include "neck_layout.h"

#define TILE_ROWS 6
#define PANEL 16
#define CHUNK 48  /* query rows per pass through a block: a multiple of TILE_ROWS */

static int round_up(int value, int step) { return (value + step - 1) / step * step; }

/* Whether this CPU runs the kernel; compiled for the baseline ISA so that it is safe to call anywhere. */
__attribute__((target("arch=x86-64"))) int neck_cpu_supported(void) {
    __builtin_cpu_init();
    return __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
}

/* ---- vector functions (fp32 x 8) ---- */

static inline float horizontal_sum(__m256 v) {
    __m128 s = _mm_add_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps(v, 1));
    s = _mm_add_ps(s, _mm_movehl_ps(s, s));
    return _mm_cvtss_f32(_mm_add_ss(s, _mm_movehdup_ps(s)));
}

static inline float horizontal_max(__m256 v) {
    __m128 s = _mm_max_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps(v, 1));
    s = _mm_max_ps(s, _mm_movehl_ps(s, s));
    return _mm_cvtss_f32(_mm_max_ss(s, _mm_movehdup_ps(s)));
}

/* Lanes below `count` all ones, the others zero. */
static inline __m256 first_lanes(int count) {
    const __m256i index = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
    return _mm256_castsi256_ps(_mm256_cmpgt_epi32(_mm256_set1_epi32(count), index));
}

/* exp(x) = 2^n exp(r), r = x - n ln 2 in two parts, exp(r) by a degree-7 polynomial (relative error
 * about 1e-7); x is clamped to [-87, 88], so 2^n stays a normal number. */
static inline __m256 exp_accurate(__m256 x) {
    x = _mm256_min_ps(_mm256_max_ps(x, _mm256_set1_ps(-87.0f)), _mm256_set1_ps(88.0f));
    const __m256 n = _mm256_round_ps(_mm256_mul_ps(x, _mm256_set1_ps(1.44269504f)),
                                     _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC);
    __m256 r = _mm256_fnmadd_ps(n, _mm256_set1_ps(0.693359375f), x);
    r = _mm256_fnmadd_ps(n, _mm256_set1_ps(-2.12194440e-4f), r);
    __m256 p = _mm256_set1_ps(1.9875691500e-4f);
    p = _mm256_fmadd_ps(p, r, _mm256_set1_ps(1.3981999507e-3f));
    p = _mm256_fmadd_ps(p, r, _mm256_set1_ps(8.3334519073e-3f));
    p = _mm256_fmadd_ps(p, r, _mm256_set1_ps(4.1665795894e-2f));
    p = _mm256_fmadd_ps(p, r, _mm256_set1_ps(1.6666665459e-1f));
    p = _mm256_fmadd_ps(p, r, _mm256_set1_ps(5.0000001201e-1f));
    p = _mm256_fmadd_ps(_mm256_mul_ps(p, r), r, _mm256_add_ps(r, _mm256_set1_ps(1.0f)));
    const __m256i exponent = _mm256_slli_epi32(_mm256_add_epi32(_mm256_cvtps_epi32(n), _mm256_set1_epi32(127)),
                                               23);
    return _mm256_mul_ps(p, _mm256_castsi256_ps(exponent));
}

/* GELU(x) = x Phi(x), as torch's nn.GELU (erf form). With z = |x| / sqrt 2, erfc(z) =
 * t (a1 + t (a2 + ...)) exp(-z^2), t = 1 / (1 + p z) (Abramowitz & Stegun 7.1.26, |error| < 1.5e-7);
 * Phi(x) = 1 - erfc(z) / 2 for x >= 0, erfc(z) / 2 below. */
static inline __m256 gelu(__m256 x) {
    const __m256 z = _mm256_mul_ps(_mm256_andnot_ps(_mm256_set1_ps(-0.0f), x), _mm256_set1_ps(0.70710678f));
    const __m256 t = _mm256_div_ps(_mm256_set1_ps(1.0f), _mm256_fmadd_ps(z, _mm256_set1_ps(0.3275911f),
                                                                         _mm256_set1_ps(1.0f)));
    __m256 p = _mm256_set1_ps(1.061405429f);
    p = _mm256_fmadd_ps(p, t, _mm256_set1_ps(-1.453152027f));
    p = _mm256_fmadd_ps(p, t, _mm256_set1_ps(1.421413741f));
    p = _mm256_fmadd_ps(p, t, _mm256_set1_ps(-0.284496736f));
    p = _mm256_fmadd_ps(p, t, _mm256_set1_ps(0.254829592f));
    const __m256 half_erfc = _mm256_mul_ps(_mm256_mul_ps(_mm256_mul_ps(p, t), _mm256_set1_ps(0.5f)),
                                           exp_accurate(_mm256_mul_ps(_mm256_mul_ps(z, z),
                                                                      _mm256_set1_ps(-1.0f))));
    const __m256 positive = _mm256_cmp_ps(x, _mm256_setzero_ps(), _CMP_GE_OQ);
    const __m256 phi = _mm256_blendv_ps(half_erfc, _mm256_sub_ps(_mm256_set1_ps(1.0f), half_erfc), positive);
    return _mm256_mul_ps(x, phi);
}

/* ---- matrix products ---- */

/* With v = a . W (+ bias): STORE out = v; GELU_STORE out = GELU(v); ADD_RESIDUAL out = residual + v;
 * ACCUMULATE out += residual + v (out may be residual); SCALE_ROWS out = scale[row] v. */
enum Epilogue { STORE, GELU_STORE, ADD_RESIDUAL, ACCUMULATE, SCALE_ROWS };

typedef struct {
    const float *a;
    int lda, rows;     /* rows: a multiple of TILE_ROWS */
    const float *w;    /* packed [n/16][k][16] */
    int k, n;
    const float *bias; /* n floats, or NULL */
    enum Epilogue epilogue;
    float *out;
    int ldo;
    const float *residual; /* leading dimension ldo */
    const float *scale;    /* a factor per row (SCALE_ROWS) */
    int columns;           /* output columns stored: n, or fewer (a head narrower than its panels) */
} Product;

#define ROW(i)                                                     \
    x = _mm256_broadcast_ss(a##i + p);                             \
    c##i##0 = _mm256_fmadd_ps(x, b0, c##i##0);                     \
    c##i##1 = _mm256_fmadd_ps(x, b1, c##i##1);

#define SAVE(i)                                                    \
    _mm256_store_ps(tile[i], c##i##0);                             \
    _mm256_store_ps(tile[i] + 8, c##i##1);

/* tile = a[0 : 6, 0 : k] . panel, the panel being k rows of 16 columns. */
static inline void multiply_tile(const float *a, int lda, const float *panel, int k, float tile[6][16]) {
    __m256 c00 = _mm256_setzero_ps(), c01 = c00, c10 = c00, c11 = c00, c20 = c00, c21 = c00;
    __m256 c30 = c00, c31 = c00, c40 = c00, c41 = c00, c50 = c00, c51 = c00;
    const float *a0 = a, *a1 = a + lda, *a2 = a + 2 * lda, *a3 = a + 3 * lda, *a4 = a + 4 * lda,
                *a5 = a + 5 * lda;
#pragma GCC unroll 4
    for (int p = 0; p < k; p++, panel += PANEL) {
        const __m256 b0 = _mm256_loadu_ps(panel), b1 = _mm256_loadu_ps(panel + 8);
        __m256 x;
        ROW(0) ROW(1) ROW(2) ROW(3) ROW(4) ROW(5)
    }
    SAVE(0) SAVE(1) SAVE(2) SAVE(3) SAVE(4) SAVE(5)
}

/* Bias, epilogue and store of the tile at rows m.., columns n.. while it is in L1. */
static void finish_tile(const Product *job, int m, int n, float tile[6][16]) {
    for (int r = 0; r < TILE_ROWS; r++)
        for (int half = 0; half < 2; half++) {
            const int column = n + 8 * half;
            if (column >= job->columns) break;
            __m256 v = _mm256_load_ps(tile[r] + 8 * half);
            if (job->bias) v = _mm256_add_ps(v, _mm256_loadu_ps(job->bias + column));
            const size_t at = (size_t)(m + r) * job->ldo + column;
            switch (job->epilogue) {
            case GELU_STORE: v = gelu(v); break;
            case ADD_RESIDUAL: v = _mm256_add_ps(v, _mm256_loadu_ps(job->residual + at)); break;
            case ACCUMULATE:
                v = _mm256_add_ps(_mm256_add_ps(v, _mm256_loadu_ps(job->residual + at)),
                                  _mm256_loadu_ps(job->out + at));
                break;
            case SCALE_ROWS: v = _mm256_mul_ps(v, _mm256_set1_ps(job->scale[m + r])); break;
            case STORE: break;
            }
            _mm256_storeu_ps(job->out + at, v);
        }
}

/* Column panels outside, row tiles inside: each panel of W is read from memory once and then served
 * from L1/L2 for every row tile, while the activations (a chunk of rows) stay in L1/L2. */
static void multiply(const Product *job) {
    float tile[6][16] __attribute__((aligned(32)));
    for (int n = 0; n < job->n; n += PANEL) {
        const float *panel = job->w + (size_t)n * job->k;
        for (int m = 0; m < job->rows; m += TILE_ROWS) {
            multiply_tile(job->a + (size_t)m * job->lda, job->lda, panel, job->k, tile);
            finish_tile(job, m, n, tile);
        }
    }
}

/* out[m, n] = epilogue(a[m, :] . W[:, n] + bias[n]) for a layer's full output width. */
static void linear(const float *a, int lda, int rows, const Linear *layer, enum Epilogue epilogue,
                   float *out, int ldo, const float *residual) {
    const Product job = {a, lda, rows, layer->weight, layer->in, layer->out, layer->bias, epilogue, out, ldo,
                         residual, NULL, layer->out};
    multiply(&job);
}

/* ---- normalisation and pooling ---- */

/* Mean and 1 / standard deviation of a row of `channels` (a multiple of 8) floats, two passes. */
static void row_moments(const float *row, int channels, float eps, __m256 *mean, __m256 *rstd) {
    __m256 sum = _mm256_setzero_ps();
    for (int c = 0; c < channels; c += 8) sum = _mm256_add_ps(sum, _mm256_loadu_ps(row + c));
    *mean = _mm256_set1_ps(horizontal_sum(sum) / channels);
    __m256 squares = _mm256_setzero_ps();
    for (int c = 0; c < channels; c += 8) {
        const __m256 d = _mm256_sub_ps(_mm256_loadu_ps(row + c), *mean);
        squares = _mm256_fmadd_ps(d, d, squares);
    }
    *rstd = _mm256_set1_ps(1.0f / sqrtf(horizontal_sum(squares) / channels + eps));
}

/* LayerNorm of `rows` rows, optionally followed by GELU (the reduction's norm). */
static void layer_norm(const float *x, int rows, int channels, const Norm *norm, int apply_gelu, float *out) {
    for (int r = 0; r < rows; r++) {
        const float *row = x + (size_t)r * channels;
        __m256 mean, rstd;
        row_moments(row, channels, norm->eps, &mean, &rstd);
        for (int c = 0; c < channels; c += 8) {
            __m256 v = _mm256_mul_ps(_mm256_sub_ps(_mm256_loadu_ps(row + c), mean), rstd);
            v = _mm256_fmadd_ps(v, _mm256_loadu_ps(norm->gamma + c), _mm256_loadu_ps(norm->beta + c));
            if (apply_gelu) v = gelu(v);
            _mm256_storeu_ps(out + (size_t)r * channels + c, v);
        }
    }
}

/* out = x * gamma + beta per channel. */
static void affine(const float *x, int rows, int channels, const Norm *norm, float *out) {
    for (int r = 0; r < rows; r++)
        for (int c = 0; c < channels; c += 8) {
            const size_t at = (size_t)r * channels + c;
            _mm256_storeu_ps(out + at, _mm256_fmadd_ps(_mm256_loadu_ps(x + at), _mm256_loadu_ps(norm->gamma + c),
                                                       _mm256_loadu_ps(norm->beta + c)));
        }
}

/* Average pooling (kernel = stride = pool, floor mode) of a side x side token map; with `eps` > 0 each
 * token is first normalised (LayerNorm without its affine part), so the normalised map is never stored. */
static void average_pool(const float *x, int side, int channels, int pool, float eps, float *out) {
    const int out_side = side / pool;
    const __m256 weight = _mm256_set1_ps(1.0f / (pool * pool));
    for (int i = 0; i < out_side; i++)
        for (int j = 0; j < out_side; j++) {
            float *o = out + ((size_t)i * out_side + j) * channels;
            memset(o, 0, (size_t)channels * sizeof(float));
            for (int a = 0; a < pool; a++)
                for (int b = 0; b < pool; b++) {
                    const float *row = x + ((size_t)(i * pool + a) * side + j * pool + b) * channels;
                    __m256 mean = _mm256_setzero_ps(), rstd = _mm256_set1_ps(1.0f);
                    if (eps > 0) row_moments(row, channels, eps, &mean, &rstd);
                    const __m256 factor = _mm256_mul_ps(rstd, weight);
                    for (int c = 0; c < channels; c += 8)
                        _mm256_storeu_ps(o + c, _mm256_fmadd_ps(_mm256_sub_ps(_mm256_loadu_ps(row + c), mean),
                                                                factor, _mm256_loadu_ps(o + c)));
                }
        }
}

/* ---- attention ---- */

/* The workspace of one block's attention: every head's keys and values, and one chunk's buffers. */
typedef struct {
    int keys, keys16, d, d16;
    float *k_packed;  /* per head: K_h^T as [keys16/16][d][16], keys beyond `keys` zero */
    float *v_packed;  /* per head: V_h as [d16/16][keys16][16], zero beyond keys and d */
    float *scores;    /* [CHUNK][keys16] */
    float *inverse;   /* [CHUNK]: 1 / the softmax sum of each row */
} Heads;

/* Pack every head's keys (transposed) and values from kv = (keys x 2 dim: k | v) into panels. */
static void pack_heads(const float *kv, int dim, int heads, Heads *s) {
    const int d = s->d;
    for (int h = 0; h < heads; h++) {
        float *kt = s->k_packed + (size_t)h * s->keys16 * d, *v = s->v_packed + (size_t)h * s->d16 * s->keys16;
        memset(kt, 0, (size_t)s->keys16 * d * sizeof(float));
        memset(v, 0, (size_t)s->d16 * s->keys16 * sizeof(float));
        for (int key = 0; key < s->keys; key++) {
            const float *k_row = kv + (size_t)key * 2 * dim + h * d, *v_row = k_row + dim;
            float *k_column = kt + (size_t)(key / PANEL) * d * PANEL + key % PANEL;
            for (int c = 0; c < d; c++) k_column[c * PANEL] = k_row[c];
            for (int c = 0; c < d; c++) v[(size_t)(c / PANEL) * s->keys16 * PANEL + key * PANEL + c % PANEL] = v_row[c];
        }
    }
}

/* Row of scores -> exp(scale (s - max s)), zero beyond `keys`; returns 1 / the sum. */
static float softmax_row(float *s, int keys, int keys16, float scale) {
    __m256 top = _mm256_set1_ps(-INFINITY);
    for (int j = 0; j < keys16; j += 8) {
        const __m256 valid = first_lanes(keys - j);
        top = _mm256_max_ps(top, _mm256_blendv_ps(_mm256_set1_ps(-INFINITY), _mm256_loadu_ps(s + j), valid));
    }
    const __m256 shift = _mm256_set1_ps(horizontal_max(top) * scale), scale8 = _mm256_set1_ps(scale);
    __m256 total = _mm256_setzero_ps();
    for (int j = 0; j < keys16; j += 8) {
        const __m256 e = _mm256_and_ps(exp_accurate(_mm256_fmsub_ps(_mm256_loadu_ps(s + j), scale8, shift)),
                                       first_lanes(keys - j));
        total = _mm256_add_ps(total, e);
        _mm256_storeu_ps(s + j, e);
    }
    return 1.0f / horizontal_sum(total);
}

/* softmax(q_h k_h^T / sqrt d) v_h of `rows` queries for every head, into out (rows x dim). */
static void attend(const float *q, int rows, int dim, int heads, Heads *s, float *out) {
    const float scale = 1.0f / sqrtf((float)s->d);
    for (int h = 0; h < heads; h++) {
        const Product scores = {q + h * s->d, dim, rows, s->k_packed + (size_t)h * s->keys16 * s->d, s->d,
                                s->keys16, NULL, STORE, s->scores, s->keys16, NULL, NULL, s->keys16};
        multiply(&scores);
        for (int r = 0; r < rows; r++)
            s->inverse[r] = softmax_row(s->scores + (size_t)r * s->keys16, s->keys, s->keys16, scale);
        const Product values = {s->scores, s->keys16, rows, s->v_packed + (size_t)h * s->d16 * s->keys16,
                                s->keys16, s->d16, NULL, SCALE_ROWS, out + h * s->d, dim, NULL, s->inverse, s->d};
        multiply(&values);
    }
}

/* ---- the neck ---- */

typedef struct {
    int rows4;  /* P4 tokens padded to TILE_ROWS */
    float *x_block, *x_sum, *x_out, *query;            /* rows4 x dim */
    float *p3_pooled, *pooled, *reduced, *source, *kv;  /* keys x dim (kv: x 2 dim) */
    int p3_pool;  /* pool of the normalised, pooled P3 in p3_pooled; 0: none yet this frame */
    float *q, *attended, *normed, *hidden;             /* one chunk */
    Heads heads;
} Work;

typedef struct { size_t tokens, keys, kv, k_packed, v_packed, chunk, hidden, scores; } Sizes;

static size_t line(size_t floats) { return (floats + 15) / 16 * 16; }

static int most_keys(int side3, int side4, int side5) {
    int keys = side3 * side3;  /* any source has at most as many keys as the largest map */
    keys = side4 * side4 > keys ? side4 * side4 : keys;
    return side5 * side5 > keys ? side5 * side5 : keys;
}

static Sizes sizes_of(int dim, int hidden, int side3, int side4, int side5) {
    const size_t keys = most_keys(side3, side4, side5), keys6 = round_up(keys, TILE_ROWS);
    const size_t keys16 = round_up(keys, PANEL);
    Sizes s;
    s.tokens = line((size_t)round_up(side4 * side4, TILE_ROWS) * dim);
    s.keys = line(keys6 * dim);
    s.kv = line(keys6 * 2 * dim);
    s.k_packed = line(keys16 * dim);
    s.v_packed = line(keys16 * 2 * dim);  /* heads x d16 <= 2 dim, heads being at least 8 wide */
    s.chunk = line((size_t)CHUNK * dim);
    s.hidden = line((size_t)CHUNK * hidden);
    s.scores = line((size_t)CHUNK * keys16 + CHUNK);
    return s;
}

size_t neck_workspace_floats(int dim, int hidden, int side3, int side4, int side5, int threads) {
    (void)threads;  /* one thread: the caller's */
    const Sizes s = sizes_of(dim, hidden, side3, side4, side5);
    return 4 * s.tokens + 4 * s.keys + s.kv + s.k_packed + s.v_packed + 3 * s.chunk + s.hidden + s.scores;
}

static Work carve(const Neck *neck) {
    const Sizes s = sizes_of(neck->dim, neck->hidden, neck->side3, neck->side4, neck->side5);
    Work w;
    float *at = neck->work;
    w.rows4 = round_up(neck->side4 * neck->side4, TILE_ROWS);
    w.x_block = at; at += s.tokens;
    w.x_sum = at; at += s.tokens;
    w.x_out = at; at += s.tokens;
    w.query = at; at += s.tokens;
    w.p3_pooled = at; at += s.keys;
    w.pooled = at; at += s.keys;
    w.reduced = at; at += s.keys;
    w.source = at; at += s.keys;
    w.kv = at; at += s.kv;
    w.p3_pool = 0;
    w.q = at; at += s.chunk;
    w.attended = at; at += s.chunk;
    w.normed = at; at += s.chunk;
    w.hidden = at; at += s.hidden;
    w.heads.d = neck->dim / neck->heads;
    w.heads.d16 = round_up(w.heads.d, PANEL);
    w.heads.k_packed = at; at += s.k_packed;
    w.heads.v_packed = at; at += s.v_packed;
    w.heads.scores = at;
    w.heads.inverse = at + (size_t)CHUNK * round_up(most_keys(neck->side3, neck->side4, neck->side5), PANEL);
    return w;
}

/* The key/value source of a block; returns the number of keys.
 * P3's LayerNorm is taken once per frame without its affine part, fused with the pooling: pool(gamma x +
 * beta) = gamma pool(x) + beta, so each P3 block only applies its own gamma and beta to the pooled tokens. */
static int block_source(const Neck *neck, const Block *b, const float *p3, const float *t5, Work *w,
                        const float **source) {
    const int dim = neck->dim;
    *source = w->source;
    if (b->source == 1) {
        const int keys = neck->side5 * neck->side5;
        layer_norm(t5, keys, dim, &b->norm3, 0, w->source);
        return keys;
    }
    if (b->source == 0 && b->pool == 1) {
        *source = w->query;
        return neck->side4 * neck->side4;
    }
    const int side = b->source == 0 ? neck->side4 : neck->side3, out_side = side / b->pool;
    const int keys = out_side * out_side;
    if (b->source == 0) {
        average_pool(w->query, side, dim, b->pool, 0.0f, w->pooled);
    } else {
        if (w->p3_pool != b->pool) {
            average_pool(p3, side, dim, b->pool, b->norm3.eps, w->p3_pooled);
            w->p3_pool = b->pool;
        }
        affine(w->p3_pooled, keys, dim, &b->norm3, w->pooled);
    }
    if (b->pool == 1) {
        *source = w->pooled;
        return keys;
    }
    linear(w->pooled, dim, round_up(keys, TILE_ROWS), &b->reduce, STORE, w->reduced, dim, NULL);
    layer_norm(w->reduced, keys, dim, &b->reduce_norm, 1, w->source);
    return keys;
}

/* Rows m .. m + rows of block(x) after the keys and values: attention, projection, MLP. */
static void run_chunk(const Neck *neck, const Block *b, const float *x, float *attended, float *out,
                      int accumulate, int m, int rows, Work *w) {
    const int dim = neck->dim;
    const size_t at = (size_t)m * dim;
    linear(w->query + at, dim, rows, &b->q, STORE, w->q, dim, NULL);
    attend(w->q, rows, dim, neck->heads, &w->heads, w->attended);
    linear(w->attended, dim, rows, &b->proj, ADD_RESIDUAL, attended + at, dim, x + at);
    layer_norm(attended + at, rows, dim, &b->norm2, 0, w->normed);
    linear(w->normed, dim, rows, &b->fc1, GELU_STORE, w->hidden, neck->hidden, NULL);
    linear(w->hidden, neck->hidden, rows, &b->fc2, accumulate ? ACCUMULATE : ADD_RESIDUAL, out + at, dim,
           attended + at);
}

/* block(x): into out, or (accumulate) added to out; x and out are distinct (rows4 x dim). */
static void run_block(const Neck *neck, const Block *b, const float *x, const float *p3, const float *t5,
                      float *out, int accumulate, Work *w) {
    const int dim = neck->dim;
    const float *source;
    layer_norm(x, w->rows4, dim, &b->norm1, 0, w->query);  /* all rows first: the self block pools them */
    const int keys = block_source(neck, b, p3, t5, w, &source);
    linear(source, dim, round_up(keys, TILE_ROWS), &b->kv, STORE, w->kv, 2 * dim, NULL);
    w->heads.keys = keys;
    w->heads.keys16 = round_up(keys, PANEL);
    pack_heads(w->kv, dim, neck->heads, &w->heads);
    float *attended = accumulate ? w->x_out : out;  /* x + attention */
    for (int m = 0; m < w->rows4; m += CHUNK)
        run_chunk(neck, b, x, attended, out, accumulate, m, w->rows4 - m < CHUNK ? w->rows4 - m : CHUNK, w);
}

/* p3 (side3^2 x dim), t4 (side4^2 x dim), t5 (side5^2 x dim) fp32 tokens -> out (side4^2 x dim) fp32. */
int neck_forward(const Neck *neck, const float *p3, const float *t4, const float *t5, float *out) {
    /* Flush denormals to zero, as inputs and results: exp's and GELU's tails make values below 1e-38,
     * and each product with one costs a microcode assist of ~100 cycles (the neck ran 4x slower). */
    const unsigned int mxcsr = _mm_getcsr();
    _mm_setcsr(mxcsr | 0x8040);
    Work w = carve(neck);
    const int dim = neck->dim, tokens = neck->side4 * neck->side4;
    memcpy(w.x_block, t4, (size_t)tokens * dim * sizeof(float));  /* padded rows: zero, then finite */
    for (int f = 0; f < neck->fusion_blocks; f++) {
        const Block *blocks = neck->blocks + 3 * f;
        run_block(neck, &blocks[0], w.x_block, p3, t5, w.x_sum, 0, &w);
        run_block(neck, &blocks[1], w.x_block, p3, t5, w.x_sum, 1, &w);
        run_block(neck, &blocks[2], w.x_block, p3, t5, w.x_sum, 1, &w);
        run_block(neck, &blocks[0], w.x_sum, p3, t5, w.x_out, 0, &w);
        run_block(neck, &blocks[0], w.x_out, p3, t5, w.x_block, 0, &w);
    }
    memcpy(out, w.x_block, (size_t)tokens * dim * sizeof(float));
    _mm_setcsr(mxcsr);
    return 0;
}

/* The vector functions on their own, for tests (count a multiple of 8). */
void neck_gelu(const float *x, float *out, int count) {
    for (int i = 0; i < count; i += 8) _mm256_storeu_ps(out + i, gelu(_mm256_loadu_ps(x + i)));
}

void neck_exp(const float *x, float *out, int count) {
    for (int i = 0; i < count; i += 8) _mm256_storeu_ps(out + i, exp_accurate(_mm256_loadu_ps(x + i)));
}
