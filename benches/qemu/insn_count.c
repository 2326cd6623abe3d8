/*
 * A QEMU TCG plugin counting the guest instructions between markers, for `make
 * bench-worst-tick-aarch64` (benches/worst_tick.rs under qemu-aarch64; docs/performance.md).
 *
 * The guest marks what it wants counted with two AArch64 instructions that execute as NOPs
 * everywhere (unallocated hint space, which the architecture defines as NOP):
 *   HINT #101  toggles collection on and off (callgrind's CALLGRIND_TOGGLE_COLLECT);
 *   HINT #102  writes the instructions collected since the last dump as one line to the
 *              output file (`out=PATH`), flushed at once, and zeroes them
 *              (callgrind's CALLGRIND_DUMP_STATS_AT, without the label: the guest keeps the
 *              labels in the same order).
 * Counting: every translated block adds its instruction count to a counter when it starts
 * (an inline add, as QEMU's own tests/plugin/insn.c counts); a marker at index i of a block of
 * n instructions knows that the n − 1 − i instructions after it are already in the counter and
 * have not run yet, so a region's count is exact: the instructions executed strictly between
 * the markers that open and close it, the markers themselves not included.
 *
 * The declarations below are the few functions and types of QEMU's plugin API version 1
 * (include/qemu/qemu-plugin.h of QEMU 7.2, which Debian does not package) that this file
 * uses; the functions are resolved in the qemu-aarch64 binary when the plugin is loaded.
 * Build: gcc -shared -fPIC -O2 -o insn_count.so insn_count.c
 * Run:   qemu-aarch64 -plugin ./insn_count.so,out=counts.txt PROGRAM ARGS
 */
#include <stdbool.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef uint64_t qemu_plugin_id_t;
typedef struct {
    const char *target_name;
    struct {
        int min;
        int cur;
    } version;
    bool system_emulation;
    union {
        struct {
            int smp_vcpus;
            int max_vcpus;
        } system;
    };
} qemu_info_t;
struct qemu_plugin_tb;
struct qemu_plugin_insn;
enum qemu_plugin_cb_flags { QEMU_PLUGIN_CB_NO_REGS, QEMU_PLUGIN_CB_R_REGS, QEMU_PLUGIN_CB_RW_REGS };
enum qemu_plugin_op { QEMU_PLUGIN_INLINE_ADD_U64 };
typedef void (*qemu_plugin_vcpu_tb_trans_cb_t)(qemu_plugin_id_t id, struct qemu_plugin_tb *tb);
typedef void (*qemu_plugin_vcpu_udata_cb_t)(unsigned int vcpu_index, void *userdata);
typedef void (*qemu_plugin_udata_cb_t)(qemu_plugin_id_t id, void *userdata);

void qemu_plugin_register_vcpu_tb_trans_cb(qemu_plugin_id_t id, qemu_plugin_vcpu_tb_trans_cb_t cb);
void qemu_plugin_register_vcpu_tb_exec_inline(struct qemu_plugin_tb *tb, enum qemu_plugin_op op,
                                              void *ptr, uint64_t imm);
void qemu_plugin_register_vcpu_insn_exec_cb(struct qemu_plugin_insn *insn,
                                            qemu_plugin_vcpu_udata_cb_t cb,
                                            enum qemu_plugin_cb_flags flags, void *userdata);
size_t qemu_plugin_tb_n_insns(const struct qemu_plugin_tb *tb);
struct qemu_plugin_insn *qemu_plugin_tb_get_insn(const struct qemu_plugin_tb *tb, size_t idx);
const void *qemu_plugin_insn_data(const struct qemu_plugin_insn *insn);
size_t qemu_plugin_insn_size(const struct qemu_plugin_insn *insn);
const char *qemu_plugin_insn_symbol(const struct qemu_plugin_insn *insn);
void qemu_plugin_register_vcpu_tb_exec_cb(struct qemu_plugin_tb *tb, qemu_plugin_vcpu_udata_cb_t cb,
                                          enum qemu_plugin_cb_flags flags, void *userdata);
void qemu_plugin_register_atexit_cb(qemu_plugin_id_t id, qemu_plugin_udata_cb_t cb, void *userdata);

__attribute__((visibility("default"))) int qemu_plugin_version = 1;

/* HINT #imm is 0xd503201f | imm << 5. */
#define HINT_TOGGLE (0xd503201fu | 101u << 5)
#define HINT_DUMP (0xd503201fu | 102u << 5)

/* Instructions of every block started so far (the inline adds). */
static uint64_t started;
/* Collected instructions since the last dump, and where the open region began. */
static uint64_t collected, opened_at;
static bool collecting;
static FILE *out;

/* With `symbols=PATH`: the collected instructions by function (the symbol of each block's
 * first instruction: a block ends at every branch and call, so it lies in one function),
 * written to PATH at exit, for a profile of the counted regions. */
struct function {
    const char *name;
    uint64_t count;
};
#define MAX_FUNCTIONS 65536
static struct function functions[MAX_FUNCTIONS];
static size_t n_functions;
static const char *symbols_path;

struct block {
    struct function *f;
    uint64_t n;
};

static struct function *function_of(const char *name) {
    if (name == NULL) {
        name = "?";
    }
    for (size_t i = 0; i < n_functions; i++) {
        if (strcmp(functions[i].name, name) == 0) {
            return &functions[i];
        }
    }
    if (n_functions == MAX_FUNCTIONS) {
        return &functions[0];
    }
    functions[n_functions].name = strdup(name);
    return &functions[n_functions++];
}

static void on_block(unsigned int vcpu, void *userdata) {
    (void)vcpu;
    struct block *b = userdata;
    if (collecting) {
        b->f->count += b->n;
    }
}

static int by_count(const void *a, const void *b) {
    uint64_t x = ((const struct function *)a)->count, y = ((const struct function *)b)->count;
    return x < y ? 1 : x > y ? -1 : 0;
}

/* A marker's userdata: its kind, and how many instructions of its block follow it. */
#define AFTER_BITS 32
static void *marker(unsigned kind, size_t after) {
    return (void *)(uintptr_t)((uint64_t)kind << AFTER_BITS | after);
}

static void on_marker(unsigned int vcpu, void *userdata) {
    (void)vcpu;
    uint64_t u = (uint64_t)(uintptr_t)userdata;
    uint64_t now = started - (u & ((1ull << AFTER_BITS) - 1));
    if (u >> AFTER_BITS == 1) {
        /* Executed so far: `now` counts this block up to and including the marker. */
        if (collecting) {
            collected += now - 1 - opened_at;
        } else {
            opened_at = now;
        }
        collecting = !collecting;
    } else {
        uint64_t total = collected + (collecting ? now - 1 - opened_at : 0);
        fprintf(out, "%llu\n", (unsigned long long)total);
        fflush(out);
        collected = 0;
        opened_at = now;
    }
}

static void on_translate(qemu_plugin_id_t id, struct qemu_plugin_tb *tb) {
    (void)id;
    size_t n = qemu_plugin_tb_n_insns(tb);
    qemu_plugin_register_vcpu_tb_exec_inline(tb, QEMU_PLUGIN_INLINE_ADD_U64, &started, n);
    if (symbols_path != NULL && n > 0) {
        struct block *b = malloc(sizeof *b);
        b->f = function_of(qemu_plugin_insn_symbol(qemu_plugin_tb_get_insn(tb, 0)));
        b->n = n;
        qemu_plugin_register_vcpu_tb_exec_cb(tb, on_block, QEMU_PLUGIN_CB_NO_REGS, b);
    }
    for (size_t i = 0; i < n; i++) {
        struct qemu_plugin_insn *insn = qemu_plugin_tb_get_insn(tb, i);
        uint32_t word;
        if (qemu_plugin_insn_size(insn) != 4) {
            continue;
        }
        memcpy(&word, qemu_plugin_insn_data(insn), 4);
        if (word == HINT_TOGGLE || word == HINT_DUMP) {
            unsigned kind = word == HINT_TOGGLE ? 1 : 2;
            qemu_plugin_register_vcpu_insn_exec_cb(insn, on_marker, QEMU_PLUGIN_CB_NO_REGS,
                                                   marker(kind, n - 1 - i));
        }
    }
}

static void at_exit(qemu_plugin_id_t id, void *userdata) {
    (void)id;
    (void)userdata;
    fclose(out);
    if (symbols_path != NULL) {
        FILE *f = fopen(symbols_path, "w");
        if (f != NULL) {
            qsort(functions, n_functions, sizeof functions[0], by_count);
            for (size_t i = 0; i < n_functions && functions[i].count > 0; i++) {
                fprintf(f, "%llu %s\n", (unsigned long long)functions[i].count, functions[i].name);
            }
            fclose(f);
        }
    }
}

__attribute__((visibility("default"))) int qemu_plugin_install(qemu_plugin_id_t id,
                                                              const qemu_info_t *info, int argc,
                                                              char **argv) {
    (void)info;
    const char *path = NULL;
    for (int i = 0; i < argc; i++) {
        if (strncmp(argv[i], "out=", 4) == 0) {
            path = argv[i] + 4;
        } else if (strncmp(argv[i], "symbols=", 8) == 0) {
            symbols_path = argv[i] + 8;
        }
    }
    if (path == NULL) {
        fprintf(stderr, "insn_count: the plugin needs out=PATH\n");
        return -1;
    }
    out = fopen(path, "w");
    if (out == NULL) {
        perror(path);
        return -1;
    }
    qemu_plugin_register_vcpu_tb_trans_cb(id, on_translate);
    qemu_plugin_register_atexit_cb(id, at_exit, NULL);
    return 0;
}
