/* bench_vm.c - prints the cost of nv_vm_run and nv_vm_verify. A benchmark, not a test: it
 * asserts nothing and is not part of `make ctest`. Build and run:
 *   cc -D_POSIX_C_SOURCE=200809L -std=c11 -O2 -Ifirmware/core -o build/bench_vm \
 *       firmware/tests/bench_vm.c firmware/core/nv_vm.c && build/bench_vm [PROGRAMS]
 *
 * Three workloads:
 *  1. "regular": one 63-instruction program (a full binary tree of height 6, 32 leaves) run
 *     over and over. Its opcode sequence repeats every run, so the branch predictor learns it:
 *     this is the VM's best case, not what the simulator sees.
 *  2. "random population": 1,000 random GP-like trees (grow method, height <= 10, the thesis's
 *     five functions; the op mix of `nervo bench eval`'s random individuals: about 35 % PUSH_TERM,
 *     14 % each of ADD, SUB, MUL, 8 % each of STEP, RELU), run one after the other like a
 *     CtrlBatch tick of 100 controllers of 10 neurons. Tens of thousands of dispatches go by
 *     before one repeats, so the predictor cannot learn the sequence: this is the cost in the
 *     evaluation loop (docs/vm.md, "Interpreter").
 *  3. PROGRAMS (optional file): real programs, run the same way. Format: u32 n_terminals,
 *     u32 count, then count times (u16 length, bytes), little-endian. The programs of
 *     `nervo bench eval`'s random population can be written with
 *       .venv/bin/python -c "import struct,sys; from nervo import _nvcore; \
 *       from nervo.sim.evaluator.bench_eval import random_images as r; \
 *       ps=[p for i in r(sys.argv[1],100,10,1)[0] for p in _nvcore.gait_decode(i)['programs']]; \
 *       nt=_nvcore.gait_decode(r(sys.argv[1],1,10,1)[0][0])['n_terminals']; \
 *       open(sys.argv[2],'wb').write(struct.pack('<II',nt,len(ps))+b''.join( \
 *       struct.pack('<H',len(p))+p for p in ps))" humanoid build/humanoid.progs
 */
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "nv_vm.h"

static double seconds(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

/* xorshift64*: the same population on every run */
static uint64_t rng_state = 0x2545F4914F6CDD1Dull;
static uint32_t rnd_below(uint32_t n)
{
    rng_state ^= rng_state >> 12;
    rng_state ^= rng_state << 25;
    rng_state ^= rng_state >> 27;
    return (uint32_t)((rng_state * 0x2545F4914F6CDD1Dull) >> 32) % n;
}

#define POP_PROGRAMS 1000u
#define POP_BYTES    (2u * 1024u * 1024u)

typedef struct population {
    uint8_t *bytes;
    size_t offset[POP_PROGRAMS + 1];   /* program k is bytes[offset[k], offset[k + 1]) */
    unsigned count;
    unsigned long n_ops;               /* instructions in one run of every program */
    uint8_t n_terminals;
} population_t;

/* One grow-method subtree in postfix; returns its stack depth. */
static unsigned grow(uint8_t *code, size_t *n, unsigned height, uint8_t n_terms)
{
    /* a leaf: always at height 1, else with probability 1/8 (about 115 instructions a
     * program, as the random height-10 individuals of `nervo bench eval`) */
    if (height <= 1 || rnd_below(8) == 0) {
        uint32_t r = rnd_below(100);
        if (r < 80) {
            code[(*n)++] = NV_OP_PUSH_TERM;
            code[(*n)++] = (uint8_t)rnd_below(n_terms);
        } else if (r < 92) {
            code[(*n)++] = NV_OP_PUSH_CONST;
            code[(*n)++] = (uint8_t)rnd_below(NV_VM_N_CONSTS);
        } else {
            q16_t v = (q16_t)rnd_below(1u << 20) - (1 << 19);
            code[(*n)++] = NV_OP_PUSH_IMM;
            for (int b = 0; b < 4; b++) code[(*n)++] = (uint8_t)((uint32_t)v >> (8 * b));
        }
        return 1;
    }
    uint32_t f = rnd_below(100);
    if (f < 72) {   /* + - * */
        unsigned da = grow(code, n, height - 1, n_terms);
        unsigned db = grow(code, n, height - 1, n_terms);
        code[(*n)++] = (uint8_t)(NV_OP_ADD + f / 24u);
        return da > db + 1 ? da : db + 1;
    }
    unsigned d = grow(code, n, height - 1, n_terms);   /* H, Max: the left subtree only */
    code[(*n)++] = f < 86 ? NV_OP_STEP : NV_OP_RELU;
    return d;
}

static int make_population(population_t *p, uint8_t n_terms)
{
    p->bytes = malloc(POP_BYTES);
    if (p->bytes == NULL) return -1;
    p->n_terminals = n_terms;
    p->n_ops = 0;
    size_t at = 0;
    for (p->count = 0; p->count < POP_PROGRAMS;) {
        size_t n = 0;
        uint8_t *code = p->bytes + at;
        grow(code, &n, 10, n_terms);
        nv_vm_info_t info;
        if (nv_vm_verify(code, n, n_terms, &info) != NV_VM_OK) continue;   /* too deep or long */
        p->offset[p->count++] = at;
        at += n;
        p->n_ops += info.n_ops;
    }
    p->offset[p->count] = at;
    return 0;
}

static int load_population(population_t *p, const char *path)
{
    FILE *f = fopen(path, "rb");
    if (f == NULL) return -1;
    uint8_t hdr[8];
    int rc = -1;
    p->bytes = malloc(POP_BYTES);
    if (p->bytes == NULL || fread(hdr, 1, 8, f) != 8) goto done;
    uint32_t nt = hdr[0] | (uint32_t)hdr[1] << 8, count = hdr[4] | (uint32_t)hdr[5] << 8;
    if (nt > 255 || count > POP_PROGRAMS) goto done;
    p->n_terminals = (uint8_t)nt;
    p->n_ops = 0;
    size_t at = 0;
    for (p->count = 0; p->count < count; p->count++) {
        uint8_t l[2];
        if (fread(l, 1, 2, f) != 2) goto done;
        size_t len = l[0] | (size_t)l[1] << 8;
        if (at + len > POP_BYTES || fread(p->bytes + at, 1, len, f) != len) goto done;
        nv_vm_info_t info;
        if (nv_vm_verify(p->bytes + at, len, p->n_terminals, &info) != NV_VM_OK) goto done;
        p->offset[p->count] = at;
        at += len;
        p->n_ops += info.n_ops;
    }
    p->offset[p->count] = at;
    rc = 0;
done:
    fclose(f);
    return rc;
}

/* Best of 5 passes of `rounds` runs of every program: ns per instruction. */
static double time_population(const population_t *p, unsigned rounds)
{
    q16_t terms[256];
    const q16_t consts[4] = {32768, -19661, 78643, 655};
    for (unsigned i = 0; i < 256; i++) terms[i] = (q16_t)rnd_below(1u << 18) - (1 << 17);
    volatile q16_t sink = 0;
    double best = 1e30;
    for (int pass = 0; pass < 5; pass++) {
        double t0 = seconds();
        for (unsigned r = 0; r < rounds; r++) {
            terms[r % p->n_terminals] += 77;   /* new sensor values each tick */
            for (unsigned k = 0; k < p->count; k++)
                sink += nv_vm_run(p->bytes + p->offset[k], p->offset[k + 1] - p->offset[k], terms,
                                  consts);
        }
        double dt = seconds() - t0;
        if (dt < best) best = dt;
    }
    (void)sink;
    return best * 1e9 / ((double)rounds * (double)p->n_ops);
}

int main(int argc, char **argv)
{
    /* post-order of a full tree: after leaf i, one operator per trailing zero bit of i + 1 */
    uint8_t code[512];
    size_t n = 0;
    for (unsigned i = 0; i < 32; i++) {
        code[n++] = (i & 1u) ? NV_OP_PUSH_CONST : NV_OP_PUSH_TERM;
        code[n++] = (uint8_t)(i & 3u);
        for (unsigned k = i + 1, level = 0; k % 2 == 0; k /= 2, level++)
            code[n++] = (uint8_t)(NV_OP_ADD + level % 3u);
    }
    nv_vm_info_t info;
    if (nv_vm_verify(code, n, 4, &info) != NV_VM_OK) return 1;
    q16_t terms[4] = {65536, -30000, 12345, 99999};
    const q16_t consts[4] = {3000, -65536, 100, 7};
    volatile q16_t sink = 0;
    const long runs = 2000000;
    double t0 = seconds();
    for (long r = 0; r < runs; r++) {
        terms[0] = (q16_t)r;
        sink += nv_vm_run(code, n, terms, consts);
    }
    double run_ns = (seconds() - t0) * 1e9 / (double)runs;
    t0 = seconds();
    for (long r = 0; r < runs / 4; r++) sink += (q16_t)nv_vm_verify(code, n, 4, &info);
    double verify_ns = (seconds() - t0) * 1e9 / (double)(runs / 4);
    (void)sink;
    printf("regular: %zu bytes, %u instructions, depth %u\n", n, info.n_ops, info.max_depth);
    printf("  nv_vm_run    %.1f ns (%.2f ns per instruction)\n", run_ns, run_ns / info.n_ops);
    printf("  nv_vm_verify %.1f ns\n", verify_ns);

    population_t pop;
    if (make_population(&pop, 32) < 0) return 1;
    printf("random population: %u programs, %lu instructions per round, %.1f per program\n",
           pop.count, pop.n_ops, (double)pop.n_ops / pop.count);
    printf("  nv_vm_run    %.2f ns per instruction\n", time_population(&pop, 200));
    free(pop.bytes);

    if (argc > 1) {
        if (load_population(&pop, argv[1]) < 0) {
            fprintf(stderr, "bench_vm: cannot read programs from %s (format in the header "
                            "comment of bench_vm.c)\n", argv[1]);
            free(pop.bytes);
            return 1;
        }
        printf("%s: %u programs, %lu instructions per round, %u terminals\n", argv[1], pop.count,
               pop.n_ops, (unsigned)pop.n_terminals);
        printf("  nv_vm_run    %.2f ns per instruction\n", time_population(&pop, 200));
        free(pop.bytes);
    }
    return 0;
}
