/* fuzz_vm.c - libFuzzer target for the VM verifier and interpreter (docs/fuzzing.md: `make fuzz-ci`, `make fuzz`).
 *
 * Input: byte 0 = n_terminals, the rest = a program. The verifier must never crash; a program
 * it accepts must run inside its arrays (ASan) and give the value of an independent,
 * bounds-checked interpreter, and the verifier must accept exactly what that interpreter runs.
 * The simulator's register form of the same program (sim/kernel/nv_regform.c) must give that
 * value too.
 * Build and run (clang: apt-get install -y clang):
 *   clang -std=c11 -O1 -g -fsanitize=fuzzer,address,undefined -Ifirmware/core -Isim/kernel \
 *       -o build/fuzz_vm firmware/tests/fuzz_vm.c firmware/core/nv_vm.c sim/kernel/nv_regform.c
 *   build/fuzz_vm -max_total_time=60 -max_len=600
 */
#include <stdlib.h>
#include <string.h>

#include "nv_fixed.h"
#include "nv_regform.h"
#include "nv_vm.h"

static int shadow(const uint8_t *code, size_t len, uint8_t n_terms, const q16_t *terms,
                  const q16_t *consts, q16_t *out)
{
    q16_t st[NV_VM_STACK_MAX], sl[NV_VM_SLOTS];
    unsigned set = 0;
    size_t d = 0, pc = 0;
    if (len == 0 || len > NV_VM_MAX_BYTES) return 0;
    while (pc < len) {
        uint8_t op = code[pc++], arg = 0;
        int32_t imm = 0;
        if (op == 0x01 || op == 0x02 || op == 0x20 || op == 0x21) {
            if (pc >= len) return 0;
            arg = code[pc++];
        } else if (op == 0x03) {
            if (len - pc < 4) return 0;
            uint32_t u = (uint32_t)code[pc] | ((uint32_t)code[pc + 1] << 8) |
                         ((uint32_t)code[pc + 2] << 16) | ((uint32_t)code[pc + 3] << 24);
            memcpy(&imm, &u, 4);
            pc += 4;
            if (imm == INT32_MIN) return 0;
        }
        switch (op) {
        case 0x01: if (arg >= n_terms || d >= 32) return 0; st[d++] = terms[arg]; break;
        case 0x02: if (arg >= 4 || d >= 32) return 0; st[d++] = consts[arg]; break;
        case 0x03: if (d >= 32) return 0; st[d++] = imm; break;
        case 0x10: case 0x11: case 0x12: {
            if (d < 2) return 0;
            q16_t b = st[--d], a = st[d - 1];
            st[d - 1] = op == 0x10 ? nv_q16_add(a, b) : op == 0x11 ? nv_q16_sub(a, b) : nv_q16_mul(a, b);
            break;
        }
        case 0x13: if (d < 1) return 0; st[d - 1] = nv_q16_step(st[d - 1]); break;
        case 0x14: if (d < 1) return 0; st[d - 1] = nv_q16_relu(st[d - 1]); break;
        case 0x20: if (arg >= 16 || d < 1) return 0; sl[arg] = st[d - 1]; set |= 1u << arg; break;
        case 0x21: if (arg >= 16 || !(set & (1u << arg)) || d >= 32) return 0; st[d++] = sl[arg]; break;
        default: return 0;
        }
    }
    if (d != 1) return 0;
    *out = st[0];
    return 1;
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    if (size < 1) return 0;
    const uint8_t n_terms = data[0];
    const uint8_t *code = data + 1;
    const size_t len = size - 1;
    q16_t terms[256], consts[4] = {NV_Q16_MAX, NV_Q16_MIN, NV_Q16_HALF, -3};
    for (unsigned i = 0; i < 256; i++) terms[i] = (q16_t)(i * 2654435761u >> 1) - (1 << 30);
    nv_vm_info_t info;
    nv_vm_err_t err = nv_vm_verify(code, len, n_terms, &info);
    q16_t want;
    int ok = shadow(code, len, n_terms, terms, consts, &want);
    if ((err == NV_VM_OK) != ok) abort();
    if (err == NV_VM_OK) {
        /* the interpreter sees only the n_terms terminals it was verified for */
        q16_t *t = malloc(n_terms ? n_terms * sizeof *t : 1);
        memcpy(t, terms, n_terms * sizeof *t);
        if (nv_vm_run(code, len, t, consts) != want) abort();
        /* the register form, as program 0 of a two-neuron controller (neuron 1 has none) */
        nv_ctrl_t c;
        memset(&c, 0, sizeof c);
        c.cpg.n = 2;
        c.n_terminals = n_terms;
        memcpy(c.consts, consts, sizeof c.consts);
        c.program[0].code = code;
        c.program[0].len = (uint16_t)len;
        nv_regform_t rf;
        q16_t feed[2];
        if (nv_regform_build(&rf, &c) != 0) abort();
        nv_regform_feed(&rf, t, feed);
        if (feed[0] != want || feed[1] != 0) abort();
        nv_regform_free(&rf);
        free(t);
    } else if (info.error_offset > (len > NV_VM_MAX_BYTES ? NV_VM_MAX_BYTES : len)) {
        abort();
    }
    return 0;
}
