/* The TReFPN neck on one core with AMX-BF16: bf16 products, fp32 accumulation and residual stream.
 *
 * OpenVINO runs this neck as ~150 separate nodes; most of their time goes into moving activations
 * between them and into its transcendental functions. Here every matrix product keeps its 32x32 result
 * block in AMX tiles and finishes it (bias, GELU, residual) while it is in L1, and exp and GELU are
 * short polynomials (relative error < 3e-6, absolute error < 5e-5), far below bf16 rounding. On this
 * project's machine, where a 512-bit vector operation costs about as much as 16 scalar ones, counting
 * vector operations is what made the difference.
 *
 * Layouts: tokens row-major (token, channel). Weights come pre-packed by the Python side into AMX's
 * VNNI order: for a (K x N) matrix, [N/16][K/2][16][2] bf16, so each 16x32 tile is one contiguous 1 KiB
 * block. In the workspace, token rows are padded to multiples of 32; padded rows hold finite values and
 * are never read as results. With more than one thread, matrix products split their column blocks,
 * attention its heads and LayerNorms their rows between the caller and a pool of workers that spin only
 * while a forward pass runs and sleep between passes (so they leave the cores to OpenVINO).
 */
#define _GNU_SOURCE  /* syscall() */
#include <immintrin.h>
#include <math.h>
#include <pthread.h>
#include <stdatomic.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <sys/syscall.h>
#include <unistd.h>

#include "neck_layout.h"

#define ARCH_REQ_XCOMP_PERM 0x1023
#define XFEATURE_XTILEDATA 18

typedef uint16_t bf16;

typedef struct {
    uint8_t palette, start_row, reserved[14];
    uint16_t colsb[16];
    uint8_t rows[16];
} TileConfig;

static int round_up(int value, int step) { return (value + step - 1) / step * step; }

int neck_request_amx(void) { return (int)syscall(SYS_arch_prctl, ARCH_REQ_XCOMP_PERM, XFEATURE_XTILEDATA); }

/* Every tile is 16 rows of 64 bytes: A = 16x32 bf16, B = 16 pairs x 16 columns, C = 16x16 fp32. */
static void configure_tiles(void) {
    TileConfig config;
    memset(&config, 0, sizeof config);
    config.palette = 1;
    for (int i = 0; i < 8; i++) {
        config.rows[i] = 16;
        config.colsb[i] = 64;
    }
    _tile_loadconfig(&config);
}

/* ---- the worker pool ---- */

typedef void (*Task)(const void *context, int part, int parts);

typedef struct Pool Pool;

typedef struct {
    Pool *pool;
    int part;
    atomic_int posted, finished;  /* generation of the task posted to / finished by this worker */
    pthread_t thread;
} Worker;

struct Pool {
    int workers;  /* threads besides the caller's */
    Worker *worker;
    Task task;
    const void *context;
    int generation;
    atomic_int session;  /* 1 while a forward pass runs: workers spin instead of sleeping */
    int quit;
    pid_t owner;  /* after a fork the workers are gone: a child process runs on its own thread */
    pthread_mutex_t lock;
    pthread_cond_t wake;
};

static void *worker_main(void *argument) {
    Worker *self = argument;
    Pool *pool = self->pool;
    for (;;) {
        pthread_mutex_lock(&pool->lock);
        while (!atomic_load(&pool->session) && !pool->quit) pthread_cond_wait(&pool->wake, &pool->lock);
        const int quit = pool->quit;
        pthread_mutex_unlock(&pool->lock);
        if (quit) return NULL;
        configure_tiles();
        while (atomic_load_explicit(&pool->session, memory_order_acquire)) {
            const int posted = atomic_load_explicit(&self->posted, memory_order_acquire);
            if (posted != atomic_load_explicit(&self->finished, memory_order_relaxed)) {
                pool->task(pool->context, self->part, pool->workers + 1);
                atomic_store_explicit(&self->finished, posted, memory_order_release);
            } else {
                _mm_pause();
            }
        }
        _tile_release();
    }
}

/* A pool for `threads` threads in all (the caller's included); NULL for one thread or on failure. */
void *neck_pool_create(int threads) {
    if (threads < 2) return NULL;
    Pool *pool = calloc(1, sizeof(Pool));
    if (!pool) return NULL;
    pool->worker = calloc(threads - 1, sizeof(Worker));
    if (!pool->worker) {
        free(pool);
        return NULL;
    }
    pool->owner = getpid();
    pthread_mutex_init(&pool->lock, NULL);
    pthread_cond_init(&pool->wake, NULL);
    for (int i = 0; i < threads - 1; i++) {
        Worker *worker = &pool->worker[i];
        worker->pool = pool;
        worker->part = i + 1;
        if (pthread_create(&worker->thread, NULL, worker_main, worker) != 0) break;
        pool->workers++;
    }
    return pool;
}

void neck_pool_destroy(void *handle) {
    Pool *pool = handle;
    if (!pool || pool->owner != getpid()) return;  /* a forked child's copy: nothing to join */
    pthread_mutex_lock(&pool->lock);
    pool->quit = 1;
    pthread_cond_broadcast(&pool->wake);
    pthread_mutex_unlock(&pool->lock);
    for (int i = 0; i < pool->workers; i++) pthread_join(pool->worker[i].thread, NULL);
    pthread_cond_destroy(&pool->wake);
    pthread_mutex_destroy(&pool->lock);
    free(pool->worker);
    free(pool);
}

/* The pool this forward pass may use: NULL in a forked child, whose copy of the pool has no workers. */
static Pool *pool_begin(Pool *pool) {
    if (!pool || !pool->workers || pool->owner != getpid()) return NULL;
    pthread_mutex_lock(&pool->lock);
    atomic_store(&pool->session, 1);
    pthread_cond_broadcast(&pool->wake);
    pthread_mutex_unlock(&pool->lock);
    return pool;
}

static void pool_end(Pool *pool) {
    if (pool) atomic_store(&pool->session, 0);
}

/* Run task(context, part, parts) for every part, part 0 on the caller's thread; return when all are done. */
static void run_parallel(Pool *pool, Task task, const void *context) {
    if (!pool || !pool->workers) {
        task(context, 0, 1);
        return;
    }
    pool->task = task;
    pool->context = context;
    const int generation = ++pool->generation;
    for (int i = 0; i < pool->workers; i++)
        atomic_store_explicit(&pool->worker[i].posted, generation, memory_order_release);
    task(context, 0, pool->workers + 1);
    for (int i = 0; i < pool->workers; i++)
        while (atomic_load_explicit(&pool->worker[i].finished, memory_order_acquire) != generation)
            _mm_pause();
}

/* ---- vector helpers (fp32 x 16) ---- */

static inline __m512 load_bf16(const bf16 *p) {
    const __m256i bits = _mm256_loadu_si256((const __m256i *)p);
    return _mm512_castsi512_ps(_mm512_slli_epi32(_mm512_cvtepu16_epi32(bits), 16));
}

static inline void store_bf16(bf16 *p, __m512 v) {
    _mm256_storeu_si256((__m256i *)p, (__m256i)_mm512_cvtneps_pbh(v));
}

/* exp(x) as 2^n 2^f, |f| <= 1/2, 2^f by its degree-5 Taylor polynomial (relative error < 3e-6). */
static inline __m512 exp_fast(__m512 x) {
    const __m512 t = _mm512_mul_ps(x, _mm512_set1_ps(1.44269504f));
    const __m512 n = _mm512_roundscale_ps(t, _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC);
    const __m512 f = _mm512_sub_ps(t, n);
    __m512 p = _mm512_set1_ps(1.33335581e-3f);
    p = _mm512_fmadd_ps(p, f, _mm512_set1_ps(9.61812911e-3f));
    p = _mm512_fmadd_ps(p, f, _mm512_set1_ps(5.55041087e-2f));
    p = _mm512_fmadd_ps(p, f, _mm512_set1_ps(2.40226507e-1f));
    p = _mm512_fmadd_ps(p, f, _mm512_set1_ps(6.93147181e-1f));
    p = _mm512_fmadd_ps(p, f, _mm512_set1_ps(1.0f));
    return _mm512_scalef_ps(p, n);
}

/* GELU(x) = x Phi(x) = relu(x) - g(|x|) with g(a) = a (1 - Phi(a)), which falls off like a Gaussian.
 * g is a degree-10 polynomial with g(0) = 0 fitted on [0, 4.25] (beyond, |x| is clamped there):
 * |error| < 5e-5 everywhere, a tenth of bf16's rounding step at 0.1, in 14 vector operations. */
static inline __m512 gelu(__m512 x) {
    const __m512 a = _mm512_min_ps(_mm512_abs_ps(x), _mm512_set1_ps(4.25f));
    __m512 p = _mm512_set1_ps(-1.57403574e-05f);
    p = _mm512_fmadd_ps(p, a, _mm512_set1_ps(0.000364947598f));
    p = _mm512_fmadd_ps(p, a, _mm512_set1_ps(-0.00350571424f));
    p = _mm512_fmadd_ps(p, a, _mm512_set1_ps(0.0175372902f));
    p = _mm512_fmadd_ps(p, a, _mm512_set1_ps(-0.0454349592f));
    p = _mm512_fmadd_ps(p, a, _mm512_set1_ps(0.0428126864f));
    p = _mm512_fmadd_ps(p, a, _mm512_set1_ps(0.0357588083f));
    p = _mm512_fmadd_ps(p, a, _mm512_set1_ps(0.0122144781f));
    p = _mm512_fmadd_ps(p, a, _mm512_set1_ps(-0.401205719f));
    p = _mm512_fmadd_ps(p, a, _mm512_set1_ps(0.500123262f));
    return _mm512_fnmadd_ps(p, a, _mm512_max_ps(x, _mm512_setzero_ps()));
}

static inline float horizontal_sum(__m512 v) { return _mm512_reduce_add_ps(v); }

/* ---- matrix products ---- */

/* With v = a . W + bias: TO_BF16 out = v; GELU_TO_BF16 out = GELU(v); TO_F32 out = v;
 * ADD_TO_F32 out = residual + v; ACCUMULATE_F32 out += residual + v (fp32 outs, out may be residual). */
enum Epilogue { TO_BF16, GELU_TO_BF16, TO_F32, ADD_TO_F32, ACCUMULATE_F32 };

typedef struct {
    const bf16 *a;
    int lda, rows;
    const Linear *layer;
    enum Epilogue epilogue;
    void *out;
    int ldo;
    const float *residual;
} Product;

/* block = a[m : m + 32, :] . W[:, n : n + 32], two row tiles by two column tiles. */
static void multiply_block(const Product *job, int m, int n, float block[32][32]) {
    const int lda = job->lda, k_pairs = job->layer->in / 2;
    const bf16 *a = job->a, *w0 = (const bf16 *)job->layer->weight + (size_t)(n / 16) * k_pairs * 32;
    const bf16 *w1 = w0 + (size_t)k_pairs * 32;
    _tile_zero(0);
    _tile_zero(1);
    _tile_zero(2);
    _tile_zero(3);
    for (int k = 0; k < job->layer->in; k += 32) {
        _tile_loadd(4, a + (size_t)m * lda + k, lda * 2);
        _tile_loadd(5, a + (size_t)(m + 16) * lda + k, lda * 2);
        _tile_loadd(6, w0 + (size_t)k * 16, 64);
        _tile_loadd(7, w1 + (size_t)k * 16, 64);
        _tile_dpbf16ps(0, 4, 6);
        _tile_dpbf16ps(1, 4, 7);
        _tile_dpbf16ps(2, 5, 6);
        _tile_dpbf16ps(3, 5, 7);
    }
    _tile_stored(0, &block[0][0], 128);
    _tile_stored(1, &block[0][16], 128);
    _tile_stored(2, &block[16][0], 128);
    _tile_stored(3, &block[16][16], 128);
}

/* Add the bias, apply the epilogue and store one 32x32 block while it is in L1. */
static void finish_block(const Product *job, int m, int n, float block[32][32]) {
    const __m512 bias0 = _mm512_loadu_ps(job->layer->bias + n);
    const __m512 bias1 = _mm512_loadu_ps(job->layer->bias + n + 16);
    const enum Epilogue epilogue = job->epilogue;
    for (int r = 0; r < 32; r++) {
        __m512 v0 = _mm512_add_ps(_mm512_load_ps(&block[r][0]), bias0);
        __m512 v1 = _mm512_add_ps(_mm512_load_ps(&block[r][16]), bias1);
        const size_t at = (size_t)(m + r) * job->ldo + n;
        if (epilogue == TO_BF16 || epilogue == GELU_TO_BF16) {
            if (epilogue == GELU_TO_BF16) {
                v0 = gelu(v0);
                v1 = gelu(v1);
            }
            store_bf16((bf16 *)job->out + at, v0);
            store_bf16((bf16 *)job->out + at + 16, v1);
            continue;
        }
        float *o = (float *)job->out + at;
        if (epilogue != TO_F32) {
            v0 = _mm512_add_ps(v0, _mm512_loadu_ps(job->residual + at));
            v1 = _mm512_add_ps(v1, _mm512_loadu_ps(job->residual + at + 16));
        }
        if (epilogue == ACCUMULATE_F32) {
            v0 = _mm512_add_ps(v0, _mm512_loadu_ps(o));
            v1 = _mm512_add_ps(v1, _mm512_loadu_ps(o + 16));
        }
        _mm512_storeu_ps(o, v0);
        _mm512_storeu_ps(o + 16, v1);
    }
}

/* The column blocks part, part + parts, ... of a product. Column blocks outside, row blocks inside:
 * each 32-column panel of W is read from memory once and then served from L1, while the activations
 * (smaller than the weights) come from L2. */
static void product_part(const void *context, int part, int parts) {
    const Product *job = context;
    float block[32][32] __attribute__((aligned(64)));
    for (int n = 32 * part; n < job->layer->out; n += 32 * parts)
        for (int m = 0; m < job->rows; m += 32) {
            multiply_block(job, m, n, block);
            finish_block(job, m, n, block);
        }
}

/* out[m, n] = epilogue(a[m, :] . W[:, n] + bias[n]) for m < rows (a multiple of 32). */
static void linear(Pool *pool, const bf16 *a, int lda, int rows, const Linear *layer, enum Epilogue epilogue,
                   void *out, int ldo, const float *residual) {
    const Product job = {a, lda, rows, layer, epilogue, out, ldo, residual};
    run_parallel(pool, product_part, &job);
}

/* ---- normalisation and pooling ---- */

/* LayerNorm of fp32 rows (channels a multiple of 16; no affine when norm->gamma is NULL), optionally
 * followed by GELU; bf16 or fp32 out. */
static void layer_norm_rows(const float *x, int first, int last, int channels, const Norm *norm,
                            int apply_gelu, bf16 *out_bf16, float *out_f32) {
    for (int r = first; r < last; r++) {
        const float *row = x + (size_t)r * channels;
        __m512 sum = _mm512_setzero_ps();
        for (int c = 0; c < channels; c += 16) sum = _mm512_add_ps(sum, _mm512_loadu_ps(row + c));
        const __m512 mean = _mm512_set1_ps(horizontal_sum(sum) / channels);
        __m512 squares = _mm512_setzero_ps();
        for (int c = 0; c < channels; c += 16) {
            __m512 d = _mm512_sub_ps(_mm512_loadu_ps(row + c), mean);
            squares = _mm512_fmadd_ps(d, d, squares);
        }
        const __m512 rstd = _mm512_set1_ps(1.0f / sqrtf(horizontal_sum(squares) / channels + norm->eps));
        for (int c = 0; c < channels; c += 16) {
            __m512 v = _mm512_mul_ps(_mm512_sub_ps(_mm512_loadu_ps(row + c), mean), rstd);
            if (norm->gamma)
                v = _mm512_fmadd_ps(v, _mm512_loadu_ps(norm->gamma + c), _mm512_loadu_ps(norm->beta + c));
            if (apply_gelu) v = gelu(v);
            if (out_bf16) store_bf16(out_bf16 + (size_t)r * channels + c, v);
            else _mm512_storeu_ps(out_f32 + (size_t)r * channels + c, v);
        }
    }
}

typedef struct {
    const float *x;
    int rows, channels;
    const Norm *norm;
    int apply_gelu;
    bf16 *out_bf16;
    float *out_f32;
} Normalisation;

static void normalisation_part(const void *context, int part, int parts) {
    const Normalisation *job = context;
    const int share = (job->rows + parts - 1) / parts, first = part * share;
    const int last = first + share < job->rows ? first + share : job->rows;
    layer_norm_rows(job->x, first, last, job->channels, job->norm, job->apply_gelu, job->out_bf16,
                    job->out_f32);
}

static void layer_norm(Pool *pool, const float *x, int rows, int channels, const Norm *norm, int apply_gelu,
                       bf16 *out_bf16, float *out_f32) {
    const Normalisation job = {x, rows, channels, norm, apply_gelu, out_bf16, out_f32};
    run_parallel(pool, normalisation_part, &job);
}

/* Average pooling (kernel = stride = pool, floor mode) of a side x side token map, fp32 or bf16 in
 * (the other pointer NULL), fp32 out. */
static void average_pool(const float *x_f32, const bf16 *x_bf16, int side, int channels, int pool,
                         float *out) {
    const int out_side = side / pool;
    const __m512 scale = _mm512_set1_ps(1.0f / (pool * pool));
    for (int i = 0; i < out_side; i++)
        for (int j = 0; j < out_side; j++)
            for (int c = 0; c < channels; c += 16) {
                __m512 sum = _mm512_setzero_ps();
                for (int a = 0; a < pool; a++)
                    for (int b = 0; b < pool; b++) {
                        const size_t at = ((size_t)(i * pool + a) * side + j * pool + b) * channels + c;
                        sum = _mm512_add_ps(sum, x_f32 ? _mm512_loadu_ps(x_f32 + at)
                                                       : load_bf16(x_bf16 + at));
                    }
                _mm512_storeu_ps(out + ((size_t)i * out_side + j) * channels + c, _mm512_mul_ps(sum, scale));
            }
}

/* out = x * gamma + beta per channel (norm NULL: out = x), rounded to bf16. */
static void affine_to_bf16(const float *x, int rows, int channels, const Norm *norm, bf16 *out) {
    for (int r = 0; r < rows; r++)
        for (int c = 0; c < channels; c += 16) {
            __m512 v = _mm512_loadu_ps(x + (size_t)r * channels + c);
            if (norm)
                v = _mm512_fmadd_ps(v, _mm512_loadu_ps(norm->gamma + c), _mm512_loadu_ps(norm->beta + c));
            store_bf16(out + (size_t)r * channels + c, v);
        }
}

/* ---- attention ---- */

/* K_h^T in VNNI blocks: tile row p of key block nb holds the dimension pair (2p, 2p+1) of 16 keys. */
static void pack_keys(const bf16 *k, int ld, int keys, int d, uint32_t *packed, int keys16) {
    for (int key = 0; key < keys16; key++) {
        uint32_t *column = packed + (size_t)(key / 16) * 256 + key % 16;
        if (key >= keys) {
            for (int pair = 0; pair < 16; pair++) column[pair * 16] = 0;
            continue;
        }
        uint32_t row[16] = {0};
        memcpy(row, k + (size_t)key * ld, d * sizeof(bf16));
        for (int pair = 0; pair < 16; pair++) column[pair * 16] = row[pair];
    }
}

/* V_h in VNNI blocks: for columns [16 half, 16 half + 16), tile row p interleaves keys 2p and 2p + 1. */
static void pack_values(const bf16 *v, int ld, int keys, int d, bf16 *packed, int keys32) {
    const __m512i low = _mm512_set_epi16(47, 15, 46, 14, 45, 13, 44, 12, 43, 11, 42, 10, 41, 9, 40, 8,
                                         39, 7, 38, 6, 37, 5, 36, 4, 35, 3, 34, 2, 33, 1, 32, 0);
    const __m512i high = _mm512_add_epi16(low, _mm512_set1_epi16(16));
    const __mmask32 columns = d >= 32 ? 0xffffffffu : (__mmask32)((1u << d) - 1);
    for (int pair = 0; pair < keys32 / 2; pair++) {
        const int key = 2 * pair;
        __m512i even = key < keys ? _mm512_maskz_loadu_epi16(columns, v + (size_t)key * ld)
                                  : _mm512_setzero_si512();
        __m512i odd = key + 1 < keys ? _mm512_maskz_loadu_epi16(columns, v + (size_t)(key + 1) * ld)
                                     : _mm512_setzero_si512();
        _mm512_storeu_si512(packed + (size_t)pair * 32, _mm512_permutex2var_epi16(even, low, odd));
        _mm512_storeu_si512(packed + (size_t)keys32 * 16 + (size_t)pair * 32,
                            _mm512_permutex2var_epi16(even, high, odd));
    }
}

/* Row r of p = exp(scale (s - max s)) in bf16, unnormalised; returns 1 / sum of the row. */
static float softmax_row(const float *s, int keys, int keys16, int keys32, float scale, bf16 *p) {
    __m512 top = _mm512_set1_ps(-INFINITY);
    for (int j = 0; j < keys; j += 16) {
        const __mmask16 valid = keys - j >= 16 ? 0xffff : (__mmask16)((1u << (keys - j)) - 1);
        top = _mm512_max_ps(top, _mm512_mask_loadu_ps(_mm512_set1_ps(-INFINITY), valid, s + j));
    }
    const __m512 shift = _mm512_set1_ps(_mm512_reduce_max_ps(top) * scale), scale16 = _mm512_set1_ps(scale);
    __m512 total = _mm512_setzero_ps();
    for (int j = 0; j < keys16; j += 16) {
        const __mmask16 valid = keys - j >= 16 ? 0xffff : (__mmask16)((1u << (keys - j)) - 1);
        const __m512 e = _mm512_maskz_mov_ps(valid, exp_fast(_mm512_fmsub_ps(_mm512_loadu_ps(s + j), scale16,
                                                                             shift)));
        total = _mm512_add_ps(total, e);
        store_bf16(p + j, e);
    }
    for (int j = keys16; j < keys32; j++) p[j] = 0;
    return 1.0f / horizontal_sum(total);
}

/* softmax(q_h k_h^T / sqrt d) v_h for every head; q (rows x dim), kv (keys x 2 dim: k | v), bf16. */
typedef struct {
    const bf16 *q;
    int rows;
    const bf16 *kv;
    int keys, dim, heads;
    bf16 *out;
    float *scratch;
    size_t scratch_floats;  /* per part */
} Attention;

/* The heads part, part + parts, ... */
/* One part's scratch: packed keys and values of a head, and the buffers of one 16-query block. */
typedef struct {
    int keys, keys16, keys32;
    bf16 *k_packed;  /* [keys16/16][16 pairs][16][2] */
    bf16 *v_packed;  /* [2][keys32/2][16][2] */
    bf16 *q_block;   /* [16][32], for heads narrower than 32 */
    bf16 *p_block;   /* [16][keys32] */
    float *scores;   /* [16][keys16] */
    float *o_block;  /* [16][32] */
} HeadScratch;

static HeadScratch head_scratch(float *scratch, int keys) {
    HeadScratch h;
    h.keys = keys;
    h.keys16 = round_up(keys, 16);
    h.keys32 = round_up(keys, 32);
    h.k_packed = (bf16 *)scratch;
    h.v_packed = h.k_packed + (size_t)h.keys16 * 32;
    h.q_block = h.v_packed + (size_t)h.keys32 * 32;
    h.p_block = h.q_block + 16 * 32;
    h.scores = (float *)(h.p_block + (size_t)16 * h.keys32);
    h.o_block = h.scores + (size_t)16 * h.keys16;
    memset(h.q_block, 0, 16 * 32 * sizeof(bf16));
    return h;
}

/* Queries m .. m + 15 of head h (its keys and values packed in s): scores, softmax, weighted values. */
static void attend_block(const Attention *job, const HeadScratch *s, int h, int m) {
    const int dim = job->dim, d = dim / job->heads;
    float inverse[16];
    if (d == 32) {
        _tile_loadd(4, job->q + (size_t)m * dim + h * d, dim * 2);
    } else {
        for (int r = 0; r < 16; r++)
            memcpy(s->q_block + r * 32, job->q + (size_t)(m + r) * dim + h * d, d * sizeof(bf16));
        _tile_loadd(4, s->q_block, 64);
    }
    for (int nb = 0; nb < s->keys16; nb += 16) {
        _tile_zero(0);
        _tile_loadd(6, s->k_packed + (size_t)nb * 32, 64);
        _tile_dpbf16ps(0, 4, 6);
        _tile_stored(0, s->scores + nb, s->keys16 * 4);
    }
    const float scale = 1.0f / sqrtf((float)d);
    for (int r = 0; r < 16; r++)
        inverse[r] = softmax_row(s->scores + (size_t)r * s->keys16, s->keys, s->keys16, s->keys32, scale,
                                 s->p_block + (size_t)r * s->keys32);
    for (int half = 0; half * 16 < d; half++) {
        _tile_zero(0);
        for (int kk = 0; kk < s->keys32; kk += 32) {
            _tile_loadd(4, s->p_block + kk, s->keys32 * 2);
            _tile_loadd(6, s->v_packed + (size_t)half * s->keys32 * 16 + (size_t)kk * 16, 64);
            _tile_dpbf16ps(0, 4, 6);
        }
        _tile_stored(0, s->o_block + half * 16, 128);
    }
    for (int r = 0; r < 16; r++)
        for (int half = 0; half * 16 < d; half++) {
            const int columns = d - half * 16 < 16 ? d - half * 16 : 16;
            const __m512 o = _mm512_mul_ps(_mm512_loadu_ps(s->o_block + r * 32 + half * 16),
                                           _mm512_set1_ps(inverse[r]));
            _mm256_mask_storeu_epi16(job->out + (size_t)(m + r) * dim + h * d + half * 16,
                                     (__mmask16)((1u << columns) - 1), (__m256i)_mm512_cvtneps_pbh(o));
        }
}

/* The heads part, part + parts, ... */
static void attention_part(const void *context, int part, int parts) {
    const Attention *job = context;
    const int dim = job->dim, d = dim / job->heads;
    HeadScratch s = head_scratch(job->scratch + job->scratch_floats * part, job->keys);
    for (int h = part; h < job->heads; h += parts) {
        pack_keys(job->kv + h * d, 2 * dim, job->keys, d, (uint32_t *)s.k_packed, s.keys16);
        pack_values(job->kv + dim + h * d, 2 * dim, job->keys, d, s.v_packed, s.keys32);
        for (int m = 0; m < job->rows; m += 16) attend_block(job, &s, h, m);
    }
}

static void attention(Pool *pool, const bf16 *q, int rows, const bf16 *kv, int keys, int dim, int heads,
                      bf16 *out, float *scratch, size_t scratch_floats) {
    const Attention job = {q, rows, kv, keys, dim, heads, out, scratch, scratch_floats};
    run_parallel(pool, attention_part, &job);
}

/* ---- the neck ---- */

typedef struct {
    int rows4;
    float *x_block, *x_sum, *x_out, *map, *reduce_f32, *p3_pooled;
    int p3_pool;  /* pool of the normalised, pooled P3 in p3_pooled; 0: none yet this frame */
    bf16 *query, *q, *source, *kv, *attended, *hidden;
    float *attention_scratch;
    size_t scratch_floats;  /* per thread */
    Pool *pool;
} Work;

/* Sizes of the workspace parts, in floats, each rounded up to a 64-byte line. */
typedef struct { size_t residual, map, keys, tokens_bf16, source_bf16, kv_bf16, hidden_bf16, scratch; } Sizes;

static size_t line(size_t floats) { return (floats + 15) / 16 * 16; }

static Sizes sizes_of(int dim, int hidden, int side3, int side4, int side5) {
    const size_t rows4 = round_up(side4 * side4, 32);
    int keys = side3 * side3;  /* any source has at most as many keys as the largest map */
    keys = side4 * side4 > keys ? side4 * side4 : keys;
    keys = side5 * side5 > keys ? side5 * side5 : keys;
    const size_t keys_pad = round_up(keys, 32);
    Sizes s;
    s.residual = line(rows4 * dim);
    s.map = line((size_t)keys * dim);
    s.keys = line(keys_pad * dim);
    s.tokens_bf16 = line(rows4 * dim / 2);
    s.source_bf16 = line(keys_pad * dim / 2);
    s.kv_bf16 = line(keys_pad * dim);
    s.hidden_bf16 = line(rows4 * hidden / 2);
    /* packed k and v, a query block, a probability block, scores and an output block */
    s.scratch = line(keys_pad * 16 + keys_pad * 16 + 256 + keys_pad * 8 + keys_pad * 16 + 512);
    return s;
}

size_t neck_workspace_floats(int dim, int hidden, int side3, int side4, int side5, int threads) {
    Sizes s = sizes_of(dim, hidden, side3, side4, side5);
    return 3 * s.residual + s.map + 2 * s.keys + 3 * s.tokens_bf16 + s.source_bf16 + s.kv_bf16 + s.hidden_bf16
           + s.scratch * (threads > 1 ? threads : 1);
}

static Work carve(const Neck *neck) {
    Sizes s = sizes_of(neck->dim, neck->hidden, neck->side3, neck->side4, neck->side5);
    Work w;
    float *at = neck->work;
    w.rows4 = round_up(neck->side4 * neck->side4, 32);
    w.x_block = at; at += s.residual;
    w.x_sum = at; at += s.residual;
    w.x_out = at; at += s.residual;
    w.map = at; at += s.map;
    w.reduce_f32 = at; at += s.keys;
    w.p3_pooled = at; at += s.keys;
    w.p3_pool = 0;
    w.query = (bf16 *)at; at += s.tokens_bf16;
    w.q = (bf16 *)at; at += s.tokens_bf16;
    w.attended = (bf16 *)at; at += s.tokens_bf16;
    w.source = (bf16 *)at; at += s.source_bf16;
    w.kv = (bf16 *)at; at += s.kv_bf16;
    w.hidden = (bf16 *)at; at += s.hidden_bf16;
    w.attention_scratch = at;
    w.scratch_floats = s.scratch;
    w.pool = neck->pool;
    return w;
}

/* The key/value source of a block as bf16 rows; returns the number of keys.
 * P3's LayerNorm is taken once per frame without its affine part, then pooled: pool(gamma x + beta) =
 * gamma pool(x) + beta, so each P3 block only applies its own gamma and beta to the pooled tokens. */
static int block_source(const Neck *neck, const Block *b, const float *p3, const float *t5, Work *w,
                        const bf16 **source) {
    const int dim = neck->dim;
    *source = w->source;
    if (b->source == 1) {
        const int keys = neck->side5 * neck->side5;
        layer_norm(w->pool, t5, keys, dim, &b->norm3, 0, w->source, NULL);
        return keys;
    }
    if (b->source == 0 && b->pool == 1) {
        *source = w->query;
        return neck->side4 * neck->side4;
    }
    const int side = b->source == 0 ? neck->side4 : neck->side3, out_side = side / b->pool;
    const int keys = out_side * out_side;
    if (b->source == 0) {
        average_pool(NULL, w->query, side, dim, b->pool, w->reduce_f32);
        affine_to_bf16(w->reduce_f32, keys, dim, NULL, w->source);
    } else {
        if (w->p3_pool != b->pool) {
            const Norm plain = {NULL, NULL, b->norm3.eps};
            layer_norm(w->pool, p3, side * side, dim, &plain, 0, NULL, w->map);
            average_pool(w->map, NULL, side, dim, b->pool, w->p3_pooled);
            w->p3_pool = b->pool;
        }
        affine_to_bf16(w->p3_pooled, keys, dim, &b->norm3, w->source);
    }
    if (b->pool == 1) return keys;
    linear(w->pool, w->source, dim, round_up(keys, 32), &b->reduce, TO_F32, w->reduce_f32, dim, NULL);
    layer_norm(w->pool, w->reduce_f32, keys, dim, &b->reduce_norm, 1, w->source, NULL);
    return keys;
}

/* block(x): into out, or (accumulate) added to out; x and out are fp32 (rows4 x dim), distinct. */
static void run_block(const Neck *neck, const Block *b, const float *x, const float *p3, const float *t5,
                      float *out, int accumulate, Work *w) {
    const int dim = neck->dim, tokens = neck->side4 * neck->side4;
    const bf16 *source;
    layer_norm(w->pool, x, tokens, dim, &b->norm1, 0, w->query, NULL);
    const int keys = block_source(neck, b, p3, t5, w, &source);
    linear(w->pool, w->query, dim, w->rows4, &b->q, TO_BF16, w->q, dim, NULL);
    linear(w->pool, source, dim, round_up(keys, 32), &b->kv, TO_BF16, w->kv, 2 * dim, NULL);
    attention(w->pool, w->q, w->rows4, w->kv, keys, dim, neck->heads, w->attended, w->attention_scratch,
              w->scratch_floats);
    float *attended = accumulate ? w->x_out : out;  /* x + attention */
    linear(w->pool, w->attended, dim, w->rows4, &b->proj, ADD_TO_F32, attended, dim, x);
    layer_norm(w->pool, attended, tokens, dim, &b->norm2, 0, w->query, NULL);
    linear(w->pool, w->query, dim, w->rows4, &b->fc1, GELU_TO_BF16, w->hidden, neck->hidden, NULL);
    linear(w->pool, w->hidden, neck->hidden, w->rows4, &b->fc2, accumulate ? ACCUMULATE_F32 : ADD_TO_F32, out,
           dim, attended);
}

/* p3 (side3^2 x dim), t4 (side4^2 x dim), t5 (side5^2 x dim) fp32 tokens -> out (side4^2 x dim) fp32. */
int neck_forward(const Neck *neck, const float *p3, const float *t4, const float *t5, float *out) {
    configure_tiles();
    Work w = carve(neck);
    w.pool = pool_begin(w.pool);
    const int dim = neck->dim, tokens = neck->side4 * neck->side4;
    const size_t size = (size_t)w.rows4 * dim;
    memset(w.x_block, 0, size * sizeof(float));
    memcpy(w.x_block, t4, (size_t)tokens * dim * sizeof(float));
    /* padded rows must stay finite through LayerNorm: zero them everywhere once */
    memset(w.query, 0, size * sizeof(bf16));
    for (int f = 0; f < neck->fusion_blocks; f++) {
        const Block *blocks = neck->blocks + 3 * f;
        run_block(neck, &blocks[0], w.x_block, p3, t5, w.x_sum, 0, &w);
        run_block(neck, &blocks[1], w.x_block, p3, t5, w.x_sum, 1, &w);
        run_block(neck, &blocks[2], w.x_block, p3, t5, w.x_sum, 1, &w);
        run_block(neck, &blocks[0], w.x_sum, p3, t5, w.x_out, 0, &w);
        run_block(neck, &blocks[0], w.x_out, p3, t5, w.x_block, 0, &w);
    }
    memcpy(out, w.x_block, (size_t)tokens * dim * sizeof(float));
    pool_end(w.pool);
    _tile_release();
    return 0;
}

/* The vector functions on their own, for tests (count a multiple of 16). */
void neck_gelu(const float *x, float *out, int count) {
    for (int i = 0; i < count; i += 16) _mm512_storeu_ps(out + i, gelu(_mm512_loadu_ps(x + i)));
}

void neck_exp(const float *x, float *out, int count) {
    for (int i = 0; i < count; i += 16) _mm512_storeu_ps(out + i, exp_fast(_mm512_loadu_ps(x + i)));
}
