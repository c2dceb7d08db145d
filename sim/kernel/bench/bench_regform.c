/* bench_regform.c - prints what one feed instruction costs on the firmware's stack machine
 * (nv_vm_run) and in the simulator's register form (nv_regform_feed), on real programs. A
 * benchmark, not a test: it asserts only that both give the same feeds, and is not part of
 * `make test`. Build and run (PROGRAMS as firmware/tests/bench_vm.c writes them; NEURONS the
 * controller's size, 12 for the cheetah):
 *   cc -D_POSIX_C_SOURCE=200809L -std=c11 -O2 -Ifirmware/core -Isim/kernel -o build/bench_regform \
 *       sim/kernel/bench/bench_regform.c sim/kernel/nv_regform.c firmware/core/nv_vm.c
 *   build/bench_regform PROGRAMS NEURONS
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "nv_regform.h"
#include "nv_vm.h"

static double seconds(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

int main(int argc, char **argv)
{
    if (argc != 3) {
        fprintf(stderr, "usage: %s PROGRAMS NEURONS\n", argv[0]);
        return 2;
    }
    FILE *f = fopen(argv[1], "rb");
    const int neurons = atoi(argv[2]);
    uint32_t hdr[2];
    if (f == NULL || fread(hdr, 4, 2, f) != 2 || neurons < 1 || neurons > (int)NV_MAX_NEURONS) {
        fprintf(stderr, "cannot read %s, or NEURONS not in 1..32\n", argv[1]);
        return 2;
    }
    const uint32_t nt = hdr[0], count = hdr[1];
    const int nctrl = (int)(count / (uint32_t)neurons);
    nv_ctrl_t *ctrl = calloc((size_t)nctrl, sizeof *ctrl);
    nv_regform_t *rf = calloc((size_t)nctrl, sizeof *rf);
    long ops = 0;
    for (int c = 0; c < nctrl; c++) {
        ctrl[c].cpg.n = (uint8_t)neurons;
        ctrl[c].n_terminals = (uint8_t)nt;
        for (int k = 0; k < 4; k++) ctrl[c].consts[k] = (q16_t)(65536 * (k + 1) / 3);
        for (int i = 0; i < neurons; i++) {
            uint16_t len;
            if (fread(&len, 2, 1, f) != 1) return 2;
            uint8_t *code = malloc(len);
            if (fread(code, 1, len, f) != len) return 2;
            nv_vm_info_t info;
            if (nv_vm_verify(code, len, (uint8_t)nt, &info) != NV_VM_OK) {
                fprintf(stderr, "program %d of controller %d fails nv_vm_verify\n", i, c);
                return 2;
            }
            ops += info.n_ops;
            ctrl[c].program[i].code = code;
            ctrl[c].program[i].len = len;
        }
        if (nv_regform_build(&rf[c], &ctrl[c]) != 0) return 2;
    }
    q16_t term[NV_MAX_TERMINALS];
    q16_t feed_a[NV_MAX_NEURONS], feed_b[NV_MAX_NEURONS];
    uint64_t sum = 0;
    const int ticks = 200;
    double t_stack = 1e9, t_reg = 1e9;
    for (int round = 0; round < 3; round++) {
        double t0 = seconds();
        for (int t = 0; t < ticks; t++) {
            for (uint32_t k = 0; k < nt; k++) term[k] = (q16_t)((int32_t)(k * 7919 + t * 104729) % 131072 - 65536);
            for (int c = 0; c < nctrl; c++)
                for (int i = 0; i < neurons; i++)
                    sum += (uint32_t)nv_vm_run(ctrl[c].program[i].code, ctrl[c].program[i].len,
                                               term, ctrl[c].consts);
        }
        double t1 = seconds();
        for (int t = 0; t < ticks; t++) {
            for (uint32_t k = 0; k < nt; k++) term[k] = (q16_t)((int32_t)(k * 7919 + t * 104729) % 131072 - 65536);
            for (int c = 0; c < nctrl; c++) {
                nv_regform_feed(&rf[c], term, feed_b);
                sum += (uint32_t)feed_b[0];
            }
        }
        double t2 = seconds();
        if (t1 - t0 < t_stack) t_stack = t1 - t0;
        if (t2 - t1 < t_reg) t_reg = t2 - t1;
    }
    /* the same feeds */
    int differ = 0;
    for (int c = 0; c < nctrl; c++) {
        nv_regform_feed(&rf[c], term, feed_b);
        for (int i = 0; i < neurons; i++) {
            feed_a[i] = nv_vm_run(ctrl[c].program[i].code, ctrl[c].program[i].len, term,
                                  ctrl[c].consts);
            differ += feed_a[i] != feed_b[i];
        }
    }
    const double n = (double)ops * ticks;
    printf("%d controllers of %d programs, %.1f instructions per controller, %u register ops "
           "in all\n", nctrl, neurons, (double)ops / nctrl, rf[0].n_ops);
    printf("ns per instruction: stack machine (nv_vm_run) %.2f, register form %.2f; "
           "feeds that differ: %d (checksum %llu)\n", 1e9 * t_stack / n, 1e9 * t_reg / n, differ,
           (unsigned long long)sum);
    return differ != 0;
}
