/* The neck as the fused-neck kernels (neck_amx.c, neck_avx2.c) take it from Python (fused_neck.py).
 * Each kernel packs the weights its own way; the structures are the same, so one wrapper serves both. */
#ifndef NECK_LAYOUT_H
#define NECK_LAYOUT_H

typedef struct {
    const void *weight; /* packed in the kernel's layout (bf16 or fp32) */
    const float *bias;  /* out */
    int in, out;
} Linear;

typedef struct {
    const float *gamma, *beta;
    float eps;
} Norm;

/* One AttentionBlock. source: 0 = its own query pooled by `pool`, 1 = P5 tokens, 2 = P3 tokens pooled. */
typedef struct {
    Norm norm1, norm2, norm3, reduce_norm;
    Linear q, kv, proj, fc1, fc2, reduce;
    int source, pool;
} Block;

typedef struct {
    int dim, heads, hidden;
    int side3, side4, side5; /* P3, P4, P5 maps are side x side */
    int fusion_blocks;       /* each: self, P5 and P3 blocks, in that order */
    const Block *blocks;
    float *work;             /* workspace of neck_workspace_floats() floats, 64-byte aligned */
    void *pool;              /* from neck_pool_create(), or NULL: the caller's thread only */
} Neck;

#endif
