/* The DEM RVE law (kind = "dem_rve") through the C ABI, with a tiny 150-disc RVE: lifecycle,
 * determinism, batch = singles (digest compared across GM_NUM_THREADS by the driver),
 * save/load continuation, particles/contacts, wrong-law load. */
#include "check.h"

static const char *DEM =
    "[law]\n"
    "kind = \"dem_rve\"\n"
    "points = \"identical\"\n"
    "[law.rve.particles]\n"
    "count = 150\n";

#define N 4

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
    CHECK_OK(gm_model_new(DEM, &m));
    CHECK(strcmp(gm_model_law(m), "dem_rve") == 0);
    size_t count = 0, w = 0;
    CHECK_OK(gm_model_state_count(m, &count));
    char names[1024];
    CHECK_OK(gm_state_names(m, names, sizeof names, &w));
    CHECK(strstr(names, "void_ratio") != NULL && strstr(names, "coordination") != NULL);

    gm_point *bp[N], *sp[N];
    for (int k = 0; k < N; k++) {
        CHECK_OK(gm_init_point(m, (uint64_t)k, &bp[k]));
        CHECK_OK(gm_init_point(m, (uint64_t)k, &sp[k]));
    }
    /* Starts in equilibrium at compression; identical points are bitwise identical. */
    double s0[3], s1[3], t[9], r;
    const double zero[3] = {0, 0, 0};
    CHECK_OK(gm_update(bp[0], zero, s0, t, &r));
    CHECK_OK(gm_update(bp[1], zero, s1, t, &r));
    CHECK(memcmp(s0, s1, sizeof s0) == 0);
    CHECK(s0[0] < 0 && s0[1] < 0);
    CHECK_OK(gm_revert(bp[0]));
    CHECK_OK(gm_revert(bp[1]));

    /* Particles and contacts: size queries, then the data. */
    CHECK_OK(gm_point_particles(bp[0], NULL, 0, &w));
    CHECK(w == 3 * 150);
    double *xyr = malloc(w * sizeof *xyr);
    CHECK(xyr != NULL);
    CHECK_OK(gm_point_particles(bp[0], xyr, w, &w));
    for (size_t i = 0; i < w; i += 3) CHECK(xyr[i + 2] > 0);
    free(xyr);
    CHECK_OK(gm_point_contacts(bp[0], NULL, 0, &w));
    CHECK(w > 0 && w % 5 == 0);

    /* Same increment twice: bitwise; update -> revert -> update: bitwise. */
    const double de[3] = {-2e-4, 1e-4, 1e-4};
    double a[3], ta[9], ra, b[3], tb[9], rb;
    CHECK_OK(gm_update(bp[0], de, a, ta, &ra));
    CHECK_OK(gm_update(bp[0], de, b, tb, &rb));
    CHECK(memcmp(a, b, sizeof a) == 0 && memcmp(ta, tb, sizeof ta) == 0 && ra == rb);
    CHECK_OK(gm_revert(bp[0]));
    CHECK_OK(gm_update(bp[0], de, b, tb, &rb));
    CHECK(memcmp(a, b, sizeof a) == 0 && memcmp(ta, tb, sizeof ta) == 0 && ra == rb);
    CHECK_OK(gm_revert(bp[0]));
    CHECK(a[0] < s0[0]); /* more compression in xx */

    /* Batch equals singles over a few steps. */
    uint64_t h = 0xcbf29ce484222325ull;
    double bde[3 * N], bs[3 * N], bt[9 * N], br[N];
    gm_status each[N];
    for (int step = 0; step < 2; step++) {
        for (int k = 0; k < N; k++) {
            bde[3 * k + 0] = -1e-4 * (k + 1);
            bde[3 * k + 1] = 5e-5 * (step + 1);
            bde[3 * k + 2] = 2e-5 * (k - 1);
        }
        CHECK_OK(gm_update_batch(bp, N, bde, bs, bt, br, each));
        for (int k = 0; k < N; k++) {
            double s[3], tt[9], rr;
            CHECK_OK(gm_update(sp[k], &bde[3 * k], s, tt, &rr));
            CHECK(each[k] == GM_OK);
            CHECK(memcmp(s, &bs[3 * k], sizeof s) == 0 && memcmp(tt, &bt[9 * k], sizeof tt) == 0 && rr == br[k]);
        }
        h = digest(h, bs, sizeof bs);
        h = digest(h, bt, sizeof bt);
        CHECK_OK(gm_commit_batch(bp, N));
        for (int k = 0; k < N; k++) CHECK_OK(gm_commit(sp[k]));
    }
    double st[64];
    CHECK(count <= 64);
    CHECK_OK(gm_state(bp[N - 1], st, 64, &w));
    CHECK(w == count && st[0] > 0); /* p compression positive */
    h = digest(h, st, w * sizeof(double));

    /* Save/load continuation is bitwise identical. */
    size_t n = 0;
    CHECK_OK(gm_point_save(bp[2], NULL, 0, &n));
    uint8_t *buf = malloc(n);
    CHECK(buf != NULL);
    CHECK_OK(gm_point_save(bp[2], buf, n, &w));
    gm_point *q = NULL;
    CHECK_OK(gm_point_load(m, buf, n, &q));
    for (int k = 0; k < 2; k++) {
        const double d[3] = {-1e-4, 0, 2e-4 * k};
        double x[3], tx[9], rx, y[3], ty[9], ry;
        CHECK_OK(gm_update(bp[2], d, x, tx, &rx));
        CHECK_OK(gm_update(q, d, y, ty, &ry));
        CHECK(memcmp(x, y, sizeof x) == 0 && memcmp(tx, ty, sizeof tx) == 0 && rx == ry);
        CHECK_OK(gm_commit(bp[2]));
        CHECK_OK(gm_commit(q));
    }
    /* Per-call consistent tangent (perturbation of the RVE) is available and finite. */
    double tc[9];
    CHECK_OK(gm_update_tangent(q, de, GM_TANGENT_CONSISTENT, a, tc, &ra));
    for (int i = 0; i < 9; i++) CHECK(isfinite(tc[i]));
    /* Errors: NaN increment leaves the committed state; a DEM buffer is not an elastic point. */
    const double bad[3] = {0, NAN, 0};
    CHECK_STATUS(gm_update(q, bad, a, ta, &ra), GM_ERR_INVALID_INPUT);
    size_t n2 = 0;
    CHECK_OK(gm_point_save(bp[2], NULL, 0, &n2));
    uint8_t *buf2 = malloc(n2), *buf3 = malloc(n2);
    CHECK(buf2 != NULL && buf3 != NULL);
    CHECK_OK(gm_point_save(bp[2], buf2, n2, &w));
    CHECK_OK(gm_point_save(q, buf3, n2, &w));
    CHECK(w == n2 && memcmp(buf2, buf3, n2) == 0);
    gm_model *em = NULL;
    CHECK_OK(gm_model_new("[law]\nkind = \"linear_elastic\"\nyoung = 1e8\npoisson = 0.3\n", &em));
    gm_point *z = NULL;
    CHECK_STATUS(gm_point_load(em, buf, n, &z), GM_ERR_VERSION_MISMATCH);
    buf[n / 3] ^= 0x40;
    CHECK_STATUS(gm_point_load(m, buf, n, &z), GM_ERR_CORRUPT_DATA);
    CHECK(z == NULL);
    free(buf);
    free(buf2);
    free(buf3);
    gm_point_free(q);
    gm_model_free(em);
    for (int k = 0; k < N; k++) {
        gm_point_free(bp[k]);
        gm_point_free(sp[k]);
    }
    gm_model_free(m);
    printf("dem digest %016llx\n", (unsigned long long)h);
    return 0;
}
