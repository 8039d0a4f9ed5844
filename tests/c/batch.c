/* gm_update_batch equals single gm_update calls bitwise, with per-point statuses. Prints a
 * digest of all outputs so the driver can compare runs under GM_NUM_THREADS=1 and 2. */
#include "check.h"

#define N 97

static const char *DP =
    "tangent = \"consistent\"\n"
    "[law]\n"
    "kind = \"drucker_prager\"\n"
    "young = 1e8\npoisson = 0.3\nfriction_angle = 30\ncohesion = 1e4\nhardening = 1e6\n"
    "initial_stress = [-1e5, -1e5, 0]\n";

static uint64_t digest(uint64_t h, const void *data, size_t n) {
    const unsigned char *b = data;
    for (size_t i = 0; i < n; i++) {
        h ^= b[i];
        h *= 0x100000001b3ull;
    }
    return h;
}

int main(void) {
    gm_model *m = NULL;
    CHECK_OK(gm_model_new(DP, &m));
    gm_point *bp[N], *sp[N];
    for (int k = 0; k < N; k++) {
        CHECK_OK(gm_init_point(m, (uint64_t)k, &bp[k]));
        CHECK_OK(gm_init_point(m, (uint64_t)k, &sp[k]));
    }
    static double de[3 * N], bs[3 * N], bt[9 * N], br[N];
    gm_status each[N];
    uint64_t h = 0xcbf29ce484222325ull;
    for (int step = 0; step < 3; step++) {
        for (int k = 0; k < N; k++) {
            /* A spread of increments, elastic and plastic. */
            double a = 1e-5 * (double)((k * 37 + step * 11) % 23 - 11);
            de[3 * k + 0] = a;
            de[3 * k + 1] = -0.7 * a + 2e-5 * step;
            de[3 * k + 2] = 1e-5 * (double)((k * 13) % 17 - 8) * (k % 3);
        }
        if (step == 1) {
            de[3 * 5 + 1] = NAN; /* one bad point: its own status, outputs untouched */
            for (int i = 0; i < 3; i++) bs[15 + i] = -1.0;
        }
        gm_status st = gm_update_batch(bp, N, de, bs, bt, br, each);
        CHECK(st == (step == 1 ? GM_ERR_INVALID_INPUT : GM_OK));
        if (step == 1) CHECK(last_error_contains("point 5"));
        for (int k = 0; k < N; k++) {
            double s[3], t[9], r;
            gm_status one = gm_update(sp[k], &de[3 * k], s, t, &r);
            CHECK(each[k] == one);
            if (one == GM_OK) {
                CHECK(memcmp(s, &bs[3 * k], sizeof s) == 0);
                CHECK(memcmp(t, &bt[9 * k], sizeof t) == 0);
                CHECK(r == br[k]);
            } else {
                CHECK(k == 5 && step == 1);
                CHECK(bs[15] == -1.0 && bs[16] == -1.0 && bs[17] == -1.0);
            }
        }
        h = digest(h, bs, sizeof bs);
        h = digest(h, bt, sizeof bt);
        CHECK_OK(gm_commit_batch(bp, N));
        for (int k = 0; k < N; k++) CHECK_OK(gm_commit(sp[k]));
        for (int k = 0; k < N; k++) {
            double a[16], b[16];
            size_t wa = 0, wb = 0;
            CHECK_OK(gm_state(bp[k], a, 16, &wa));
            CHECK_OK(gm_state(sp[k], b, 16, &wb));
            CHECK(wa == wb && memcmp(a, b, wa * sizeof(double)) == 0);
            h = digest(h, a, wa * sizeof(double));
        }
    }
    /* Revert batch drops every trial. */
    CHECK_OK(gm_update_batch(bp, N, de, bs, bt, br, each));
    CHECK_OK(gm_revert_batch(bp, N));
    for (int k = 0; k < N; k++) {
        double a[3], b[3];
        CHECK_OK(gm_stress(bp[k], a));
        CHECK_OK(gm_stress(sp[k], b));
        CHECK(memcmp(a, b, sizeof a) == 0);
    }
    for (int k = 0; k < N; k++) {
        gm_point_free(bp[k]);
        gm_point_free(sp[k]);
    }
    gm_model_free(m);
    printf("batch digest %016llx\n", (unsigned long long)h);
    return 0;
}
