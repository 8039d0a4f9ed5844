/* How much of its core this process gets right now, for benchmark records on shared machines.
 *
 *   cc -O1 -o probe benches/machine/throughput_probe.c && ./probe
 *
 * Prints one JSON line:
 *   "imul_chain_ghz": clock estimate from a chain of dependent 64-bit multiplies (latency 3
 *     cycles on recent x86 cores): stays near the core clock whatever else the core runs;
 *   "independent_adds_per_ns": throughput of 8 independent chains of integer adds: drops when
 *     another thread shares the core (a busy hyperthread sibling takes issue slots).
 * Their ratio (adds per cycle) is the number to compare between runs: about 4-5 alone on the
 * core, less when shared. x86-64 only (null elsewhere). Written for grainmat's benches. */
#include <stdio.h>
#include <time.h>

static double now(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return t.tv_sec + 1e-9 * t.tv_nsec;
}

int main(void) {
#if defined(__x86_64__)
    long n = 100000000;
    double t = now();
    __asm__ volatile(
        "mov %0, %%rcx\n"
        "1:\n"
        "imul %%rax, %%rax\n imul %%rax, %%rax\n imul %%rax, %%rax\n imul %%rax, %%rax\n"
        "dec %%rcx\n jnz 1b\n" ::"r"(n) : "rax", "rcx");
    double ghz = 12.0 * n / (now() - t) / 1e9;
    t = now();
    __asm__ volatile(
        "mov %0, %%rcx\n"
        "1:\n"
        "add %%rax, %%rax\n add %%rbx, %%rbx\n add %%rdx, %%rdx\n add %%rsi, %%rsi\n"
        "add %%r8, %%r8\n add %%r9, %%r9\n add %%r10, %%r10\n add %%r11, %%r11\n"
        "add %%rax, %%rax\n add %%rbx, %%rbx\n add %%rdx, %%rdx\n add %%rsi, %%rsi\n"
        "add %%r8, %%r8\n add %%r9, %%r9\n add %%r10, %%r10\n add %%r11, %%r11\n"
        "dec %%rcx\n jnz 1b\n" ::"r"(2 * n)
        : "rax", "rbx", "rdx", "rsi", "r8", "r9", "r10", "r11", "rcx");
    double adds = 16.0 * 2 * n / (now() - t) / 1e9;
    printf("{\"imul_chain_ghz\": %.3f, \"independent_adds_per_ns\": %.3f, \"adds_per_cycle\": %.2f}\n",
           ghz, adds, adds / ghz);
#else
    printf("{\"imul_chain_ghz\": null, \"independent_adds_per_ns\": null, \"adds_per_cycle\": null}\n");
#endif
    return 0;
}
