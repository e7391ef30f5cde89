/* The paper's CNN on bit-packed 64x64 images, one image at a time in cache.

   docs/design.md#compiled-kernel. Loaded with ctypes by polyrefine.classify.native (no
   Python C API: the call releases the GIL, so worker threads overlap). The
   network is the graph polyrefine.train exports, channels 1-2-4-8-16-32-64:

       5 x [Conv3x3 (pad 1, BatchNorm folded in) -> ReLU -> MaxPool 2x2]
       Conv3x3 -> ReLU -> Flatten (channel, row, col) -> Gemm

   Block 1 is a lookup table over the 4x4 binary input patch under each
   pooling window (kernel.first_block_table, built in Python); blocks 2-6 are
   direct convolutions on maps with a zero border, laid out so that the
   compiler vectorizes the multiply-adds: along a row for the wide maps of
   blocks 2 and 3, along the output channels for blocks 4-6.
   Max-pool before bias + ReLU equals the graph's order (one bias per window,
   ReLU monotone). Sums run in another order than ONNX Runtime's: float32
   round-off, about 1e-6 in probability.

   Parameters are one float32 array (native.pack_params gives the layout):
   table (65536 x 2), then per block 2..6 its weights and bias (C_out): blocks
   2 and 3 as (C_out, C_in, 3, 3), the graph's order, blocks 4-6 as
   (3, 3, C_in, C_out); then the dense layer (n_classes, 256) and its bias. */

#include <stdint.h>
#include <string.h>

#define S 64

#if defined(__x86_64__) && defined(__GNUC__)
#define X86 1
#endif
#define INLINE static inline __attribute__((always_inline))

/* 8 floats; the unaligned (and aliasing) variant for loads and stores of float arrays (GCC and
   Clang vector extensions: SSE pairs, AVX or AVX-512 per target clone) */
typedef float v8 __attribute__((vector_size(32)));
typedef float v8u __attribute__((vector_size(32), aligned(4), may_alias));

/* conv3x3 of a padded channel-first map (CI, H+2, H+2) -> (CO, H, H): a row
   of H = 8 G floats for OB output channels at a time, so that each input load
   feeds OB multiply-adds (blocks 2 and 3: rows of 32 and 16 floats) */
#define CONV_ROWS(NAME, H, CI, CO, OB)                                                 \
    INLINE void NAME(const float *restrict in, const float *restrict w, float *restrict conv) { \
        enum { G = (H) / 8, W2 = (H) + 2 };                                            \
        for (int o = 0; o < (CO); o += (OB)) {                                         \
            for (int y = 0; y < (H); y++) {                                            \
                v8 acc[OB][G];                                                         \
                for (int b = 0; b < (OB); b++)                                         \
                    for (int g = 0; g < G; g++) acc[b][g] = (v8){0};                   \
                for (int k = 0; k < (CI); k++) {                                       \
                    for (int dy = 0; dy < 3; dy++) {                                   \
                        const float *r = in + (k * W2 + y + dy) * W2;                  \
                        for (int dx = 0; dx < 3; dx++) {                               \
                            v8 seg[G];                                                 \
                            for (int g = 0; g < G; g++) seg[g] = *(const v8u *)(r + dx + 8 * g); \
                            for (int b = 0; b < (OB); b++) {                           \
                                float v = w[(((o + b) * (CI) + k) * 3 + dy) * 3 + dx]; \
                                for (int g = 0; g < G; g++) acc[b][g] += v * seg[g];   \
                            }                                                          \
                        }                                                              \
                    }                                                                  \
                }                                                                      \
                for (int b = 0; b < (OB); b++)                                         \
                    for (int g = 0; g < G; g++) *(v8u *)(conv + ((o + b) * (H) + y) * (H) + 8 * g) = acc[b][g]; \
            }                                                                          \
        }                                                                              \
    }

/* conv3x3 of a padded channel-last map (H+2, H+2, CI) -> (H, H, CO): the
   output channels 8 G at a time for PB pixels of a row at once, so that each
   weight load feeds PB multiply-adds (blocks 4-6: 16, 32, 64 channels) */
#define CONV_CHANNELS(NAME, H, CI, CO, PB)                                             \
    INLINE void NAME(const float *restrict in, const float *restrict w, float *restrict conv) { \
        enum { G = (CO) / 8 };                                                         \
        for (int y = 0; y < (H); y++) {                                                \
            for (int x = 0; x < (H); x += (PB)) {                                      \
                v8 acc[PB][G];                                                         \
                for (int b = 0; b < (PB); b++)                                         \
                    for (int g = 0; g < G; g++) acc[b][g] = (v8){0};                   \
                for (int dy = 0; dy < 3; dy++) {                                       \
                    for (int dx = 0; dx < 3; dx++) {                                   \
                        const float *p = in + ((y + dy) * ((H) + 2) + x + dx) * (CI);  \
                        const float *wk = w + (dy * 3 + dx) * (CI) * (CO);             \
                        for (int k = 0; k < (CI); k++) {                               \
                            v8 wv[G];                                                  \
                            for (int g = 0; g < G; g++) wv[g] = *(const v8u *)(wk + k * (CO) + 8 * g); \
                            for (int b = 0; b < (PB); b++) {                           \
                                float v = p[b * (CI) + k];                             \
                                for (int g = 0; g < G; g++) acc[b][g] += v * wv[g];    \
                            }                                                          \
                        }                                                              \
                    }                                                                  \
                }                                                                      \
                for (int b = 0; b < (PB); b++)                                         \
                    for (int g = 0; g < G; g++) *(v8u *)(conv + (y * (H) + x + b) * (CO) + 8 * g) = acc[b][g]; \
            }                                                                          \
        }                                                                              \
    }

/* max-pool 2x2 + bias + ReLU of conv (CO, H, H) or (H, H, CO) into a padded map
   (first: channel-first (CO, H/2+2, H/2+2) if FIRST_OUT, else channel-last) */
INLINE float relu(float v) { return v > 0.0f ? v : 0.0f; }
INLINE float max4(float a, float b, float c, float d) {
    float m = a > b ? a : b, n = c > d ? c : d;
    return m > n ? m : n;
}

/* channel-first conv -> channel-first padded output */
#define POOL_FIRST_FIRST(NAME, H, CO)                                                  \
    INLINE void NAME(const float *restrict conv, const float *restrict b, float *restrict out) { \
        for (int o = 0; o < (CO); o++)                                                 \
            for (int i = 0; i < (H) / 2; i++)                                          \
                for (int j = 0; j < (H) / 2; j++) {                                    \
                    const float *c = conv + (o * (H) + 2 * i) * (H) + 2 * j;           \
                    out[(o * ((H) / 2 + 2) + i + 1) * ((H) / 2 + 2) + j + 1] =         \
                        relu(max4(c[0], c[1], c[H], c[(H) + 1]) + b[o]);               \
                }                                                                      \
    }
/* channel-first conv -> channel-last padded output */
#define POOL_FIRST_LAST(NAME, H, CO)                                                   \
    INLINE void NAME(const float *restrict conv, const float *restrict b, float *restrict out) { \
        for (int o = 0; o < (CO); o++)                                                 \
            for (int i = 0; i < (H) / 2; i++)                                          \
                for (int j = 0; j < (H) / 2; j++) {                                    \
                    const float *c = conv + (o * (H) + 2 * i) * (H) + 2 * j;           \
                    out[((i + 1) * ((H) / 2 + 2) + j + 1) * (CO) + o] =                \
                        relu(max4(c[0], c[1], c[H], c[(H) + 1]) + b[o]);               \
                }                                                                      \
    }
/* channel-last conv -> channel-last padded output */
#define POOL_LAST_LAST(NAME, H, CO)                                                    \
    INLINE void NAME(const float *restrict conv, const float *restrict b, float *restrict out) { \
        for (int i = 0; i < (H) / 2; i++)                                              \
            for (int j = 0; j < (H) / 2; j++) {                                        \
                const float *c = conv + ((2 * i) * (H) + 2 * j) * (CO);                \
                float *q = out + ((i + 1) * ((H) / 2 + 2) + j + 1) * (CO);             \
                for (int o = 0; o < (CO); o++)                                         \
                    q[o] = relu(max4(c[o], c[(CO) + o], c[(H) * (CO) + o], c[((H) + 1) * (CO) + o]) + b[o]); \
            }                                                                          \
    }

POOL_FIRST_FIRST(pool2, 32, 4)
POOL_FIRST_LAST(pool3, 16, 8)
POOL_LAST_LAST(pool4, 8, 16)
POOL_LAST_LAST(pool5, 4, 32)

/* ---- canonical pose (polyrefine.train.Canonical, kernel.canonical_images) ----
   Keys of the eight symmetries: sums of integer weights below 2**11 over the
   set pixels, so exact in float32 in any order (the graph's values bit for
   bit). Transform t of an image x is rot90(x if t < 4 else x^T, t % 4). */

/* 64x64 bit-matrix transpose: bit j of row i <-> bit i of row j */
INLINE void transpose64(uint64_t *a) {
    uint64_t m = 0x00000000FFFFFFFFULL;
    for (int j = 32; j; j >>= 1, m ^= m << j) {
        for (int k = 0; k < 64; k = ((k | j) + 1) & ~j) {
            uint64_t t = ((a[k] >> j) ^ a[k | j]) & m;
            a[k] ^= t << j;
            a[k | j] ^= t;
        }
    }
}

/* reverse the 64 bits of x (column c -> 63 - c) */
INLINE uint64_t reverse64(uint64_t x) {
    x = ((x >> 1) & 0x5555555555555555ULL) | ((x & 0x5555555555555555ULL) << 1);
    x = ((x >> 2) & 0x3333333333333333ULL) | ((x & 0x3333333333333333ULL) << 2);
    x = ((x >> 4) & 0x0F0F0F0F0F0F0F0FULL) | ((x & 0x0F0F0F0F0F0F0F0FULL) << 4);
    x = ((x >> 8) & 0x00FF00FF00FF00FFULL) | ((x & 0x00FF00FF00FF00FFULL) << 8);
    x = ((x >> 16) & 0x0000FFFF0000FFFFULL) | ((x & 0x0000FFFF0000FFFFULL) << 16);
    return (x >> 32) | (x << 32);
}

/* the canonical pose of one image (64 rows) into out; keys (4096, 16) */
INLINE void canonical(const uint64_t *img, const float *restrict keys, uint64_t *restrict out) {
    float k[16];
    for (int q = 0; q < 16; q++) k[q] = 0.0f;
    for (int r = 0; r < S; r++) {
        uint64_t row = img[r];
        while (row) {
            const float *w = keys + (size_t)(r * S + __builtin_ctzll(row)) * 16;
            for (int q = 0; q < 16; q++) k[q] += w[q];
            row &= row - 1;
        }
    }
    float top = k[0];
    for (int t = 1; t < 8; t++) top = k[t] > top ? k[t] : top;
    int best = -1;
    float second = 0.0f;
    for (int t = 0; t < 8; t++) {
        float v = k[t] == top ? k[8 + t] : -1.0f;
        if (best < 0 || v > second) best = t, second = v;
    }
    /* t: 0 x; 1 flipRows(x^T); 2 flipRows(flipCols x); 3 flipCols(x^T);
       4 x^T; 5 flipRows x; 6 flipRows(flipCols x^T); 7 flipCols x */
    uint64_t m[S];
    memcpy(m, img, sizeof m);
    if (best == 1 || best == 3 || best == 4 || best == 6) transpose64(m);
    int flip_rows = best == 1 || best == 2 || best == 5 || best == 6;
    int flip_cols = best == 2 || best == 3 || best == 6 || best == 7;
    for (int r = 0; r < S; r++) {
        uint64_t v = m[flip_rows ? S - 1 - r : r];
        out[r] = flip_cols ? reverse64(v) : v;
    }
}

/* rows of n images in their canonical pose; 0 on success */
int pr_cnn_canonical(const uint64_t *rows, int64_t n, const float *keys, uint64_t *out) {
    if (n < 0) return 1;
    for (int64_t t = 0; t < n; t++) canonical(rows + 64 * t, keys, out + 64 * t);
    return 0;
}

#define N_TABLE (65536 * 2)
#define N_B2 (9 * 2 * 4 + 4)
#define N_B3 (9 * 4 * 8 + 8)
#define N_B4 (9 * 8 * 16 + 16)
#define N_B5 (9 * 16 * 32 + 32)
#define N_B6 (9 * 32 * 64 + 64)

/* layout and signatures of this file; native.py refuses a library of another version */
int pr_cnn_abi_version(void) { return 2; }

/* number of floats of the parameter array for n_classes outputs */
int64_t pr_cnn_param_count(int n_classes) {
    return (int64_t)N_TABLE + N_B2 + N_B3 + N_B4 + N_B5 + N_B6 + 257 * (int64_t)n_classes;
}

/* one whole network for a choice of register blocking (the best differs
   with the number of vector registers: 16 for AVX2, 32 for AVX-512) */
#define NETWORK(SUFFIX, ATTR, OB2, OB3, PB4, PB5, PB6)                                 \
    CONV_ROWS(conv2_##SUFFIX, 32, 2, 4, OB2)                                           \
    CONV_ROWS(conv3_##SUFFIX, 16, 4, 8, OB3)                                           \
    CONV_CHANNELS(conv4_##SUFFIX, 8, 8, 16, PB4)                                       \
    CONV_CHANNELS(conv5_##SUFFIX, 4, 16, 32, PB5)                                      \
    CONV_CHANNELS(conv6_##SUFFIX, 2, 32, 64, PB6)                                      \
    ATTR static void logits_##SUFFIX(const uint64_t *rows, int64_t n, const float *params, int n_classes, const float *keys, \
                                    float *out) {                                                \
    const float *table = params;                                                                 \
    const float *w2 = table + N_TABLE, *b2 = w2 + 9 * 2 * 4;                                     \
    const float *w3 = b2 + 4, *b3 = w3 + 9 * 4 * 8;                                              \
    const float *w4 = b3 + 8, *b4 = w4 + 9 * 8 * 16;                                             \
    const float *w5 = b4 + 16, *b5 = w5 + 9 * 16 * 32;                                           \
    const float *w6 = b5 + 32, *b6 = w6 + 9 * 32 * 64;                                           \
    const float *wfc = b6 + 64, *bfc = wfc + 256 * n_classes;                                    \
    /* padded maps (blocks 2, 3 channel-first, 4-6 channel-last); borders stay                   \
       zero, the convolutions' padding */                                                        \
    float m1[2 * 34 * 34], m2[4 * 18 * 18], m3[10 * 10 * 8], m4[6 * 6 * 16], m5[4 * 4 * 32];     \
    float conv[4 * 32 * 32], feat[256];                                                          \
    uint8_t nib[S + 2][32]; /* row nibbles, rows -1 and 64 zero */                               \
    uint64_t pose[S]; /* the image in its canonical pose */                                      \
    memset(nib, 0, sizeof nib);                                                                  \
    memset(m1, 0, sizeof m1);                                                                    \
    memset(m2, 0, sizeof m2);                                                                    \
    memset(m3, 0, sizeof m3);                                                                    \
    memset(m4, 0, sizeof m4);                                                                    \
    memset(m5, 0, sizeof m5);                                                                    \
    for (int64_t t = 0; t < n; t++) {                                                            \
        const uint64_t *img = rows + 64 * t;                                                     \
        if (keys) {                                                                              \
            canonical(img, keys, pose);                                                          \
            img = pose;                                                                          \
        }                                                                                        \
        for (int r = 0; r < S; r++) {                                                            \
            /* nibble j of row r: pixels 2j-1 .. 2j+2 (column -1 is the padding) */              \
            uint64_t row = img[r];                                                               \
            nib[r + 1][0] = (uint8_t)((row << 1) & 0xF);                                         \
            for (int j = 1; j < 32; j++) nib[r + 1][j] = (uint8_t)((row >> (2 * j - 1)) & 0xF);  \
        }                                                                                        \
        for (int i = 0; i < 32; i++) {                                                           \
            for (int j = 0; j < 32; j++) {                                                       \
                unsigned code = nib[2 * i][j] | nib[2 * i + 1][j] << 4 | nib[2 * i + 2][j] << 8 | (unsigned)nib[2 * i + 3][j] << 12; \
                m1[(i + 1) * 34 + j + 1] = table[2 * code];                                      \
                m1[34 * 34 + (i + 1) * 34 + j + 1] = table[2 * code + 1];                        \
            }                                                                                    \
        }                                                                                        \
        conv2_##SUFFIX(m1, w2, conv);                                                            \
        pool2(conv, b2, m2);                                                                     \
        conv3_##SUFFIX(m2, w3, conv);                                                            \
        pool3(conv, b3, m3);                                                                     \
        conv4_##SUFFIX(m3, w4, conv);                                                            \
        pool4(conv, b4, m4);                                                                     \
        conv5_##SUFFIX(m4, w5, conv);                                                            \
        pool5(conv, b5, m5);                                                                     \
        conv6_##SUFFIX(m5, w6, conv);                                                            \
        for (int p = 0; p < 4; p++)                                                              \
            for (int o = 0; o < 64; o++) feat[o * 4 + p] = relu(conv[p * 64 + o] + b6[o]);       \
        float *o = out + t * n_classes;                                                          \
        for (int k = 0; k < n_classes; k++) {                                                    \
            float acc = bfc[k];                                                                  \
            const float *wk = wfc + 256 * k;                                                     \
            for (int f = 0; f < 256; f++) acc += wk[f] * feat[f];                                \
            o[k] = acc;                                                                          \
        }                                                                                        \
    }                                                                                            \
}

NETWORK(generic, , 1, 1, 1, 1, 1)
#ifdef X86
NETWORK(avx2, __attribute__((target("avx2,fma"))), 1, 4, 4, 2, 2)
NETWORK(avx512, __attribute__((target("avx512f,avx512vl,avx2,fma"))), 4, 8, 8, 4, 2)
#endif

/* the code path pr_cnn_logits takes on this processor: 0 generic, 1 AVX2 + FMA, 2 AVX-512 */
int pr_cnn_variant(void) {
#ifdef X86
    __builtin_cpu_init();
    if (__builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512vl")) return 2;
    if (__builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma")) return 1;
#endif
    return 0;
}

/* logits (n, n_classes) of n images given as 64 rows of 64 bits each
   (bit c of rows[64 i + r] is pixel (r, c) of image i); variant -1 picks the
   processor's best (pr_cnn_variant), 0-2 force one; keys: the canonical-pose
   key matrix (4096, 16) of a graph with that layer, else NULL; 0 on success */
int pr_cnn_logits(const uint64_t *rows, int64_t n, const float *params, int64_t n_params, int n_classes, int variant,
                  const float *keys, float *out) {
    if (n_classes < 1 || n_params != pr_cnn_param_count(n_classes) || n < 0) return 1;
    int best = pr_cnn_variant();
    if (variant < 0) variant = best;
    if (variant > best) return 2;
#ifdef X86
    if (variant == 2) {
        logits_avx512(rows, n, params, n_classes, keys, out);
        return 0;
    }
    if (variant == 1) {
        logits_avx2(rows, n, params, n_classes, keys, out);
        return 0;
    }
#endif
    logits_generic(rows, n, params, n_classes, keys, out);
    return 0;
}
