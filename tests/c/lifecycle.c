/* Full lifecycle, exact linear elasticity, determinism, save/load and every error path of the
 * grainmat C ABI. Run by tests/capi_c.rs; exits non-zero on the first failed check. */
#include "check.h"

static const char *ELASTIC =
    "[law]\n"
    "kind = \"linear_elastic\"\n"
    "young = 2e8\n"
    "poisson = 0.25\n"
    "initial_stress = [-1e5, -2e5, 3e4]\n";

static const char *DP =
    "{\"tangent\": \"consistent\", \"law\": {\"kind\": \"drucker_prager\", \"young\": 1e8,"
    " \"poisson\": 0.3, \"friction_angle\": 30, \"cohesion\": 1e4, \"hardening\": 1e6,"
    " \"initial_stress\": [-1e5, -1e5, 0]}}";

#define SENTINEL 12345.678

static void fill(double *v, size_t n) {
    for (size_t i = 0; i < n; i++) v[i] = SENTINEL;
}
static int untouched(const double *v, size_t n) {
    for (size_t i = 0; i < n; i++)
        if (v[i] != SENTINEL) return 0;
    return 1;
}

/* Save the committed state into a fresh heap buffer. */
static uint8_t *save(const gm_point *p, size_t *n) {
    CHECK_OK(gm_point_save(p, NULL, 0, n));
    uint8_t *b = malloc(*n);
    CHECK(b != NULL);
    size_t w = 0;
    CHECK_OK(gm_point_save(p, b, *n, &w));
    CHECK(w == *n);
    return b;
}

static uint32_t fnv1a(const uint8_t *b, size_t n) {
    uint32_t h = 0x811c9dc5u;
    for (size_t i = 0; i < n; i++) {
        h ^= b[i];
        h *= 0x01000193u;
    }
    return h;
}

static void reseal(uint8_t *b, size_t n) {
    uint32_t h = fnv1a(b, n - 4);
    for (int i = 0; i < 4; i++) b[n - 4 + (size_t)i] = (uint8_t)(h >> (8 * i));
}

/* The committed state of p is byte-for-byte the saved one. */
static void check_committed(const gm_point *p, const uint8_t *ref, size_t nref) {
    size_t n = 0;
    uint8_t *now = save(p, &n);
    CHECK(n == nref && memcmp(now, ref, n) == 0);
    free(now);
}

static void versions(void) {
    CHECK(gm_abi_version() == GM_ABI_VERSION);
    char expect[32];
    snprintf(expect, sizeof expect, "%d.%d.%d", GM_VERSION_MAJOR, GM_VERSION_MINOR, GM_VERSION_PATCH);
    CHECK(strcmp(gm_version_string(), expect) == 0);
    CHECK(GM_ABI_VERSION == GM_VERSION_MAJOR * 10000 + GM_VERSION_MINOR * 100 + GM_VERSION_PATCH);
}

static void exact_elasticity(void) {
    gm_model *m = NULL;
    CHECK_OK(gm_model_new(ELASTIC, &m));
    CHECK(strcmp(gm_model_law(m), "linear_elastic") == 0);
    gm_point *p = NULL;
    CHECK_OK(gm_init_point(m, 7, &p));

    /* Zero increment returns the initial (equilibrium) stress. */
    const double zero[3] = {0, 0, 0};
    double s[3], t[9], r;
    CHECK_OK(gm_update(p, zero, s, t, &r));
    CHECK(s[0] == -1e5 && s[1] == -2e5 && s[2] == 3e4 && r == 1.0);

    /* Plane-strain elasticity, written out independently of the library. */
    const double E = 2e8, nu = 0.25;
    const double c = E / ((1 + nu) * (1 - 2 * nu));
    const double D[9] = {c * (1 - nu), c * nu, 0, c * nu, c * (1 - nu), 0, 0, 0, E / (2 * (1 + nu))};
    const double de[3] = {1e-4, -3e-4, 5e-4};
    CHECK_OK(gm_update(p, de, s, t, &r));
    const double s0[3] = {-1e5, -2e5, 3e4};
    for (int i = 0; i < 3; i++) {
        double expect = s0[i];
        for (int j = 0; j < 3; j++) expect += D[3 * i + j] * de[j];
        CHECK(close_rel(s[i], expect, 1e-12));
    }
    for (int k = 0; k < 9; k++) CHECK(close_rel(t[k], D[k], 1e-12));
    /* Row-major: tangent[3*0+1] = dσxx/dεyy = λ, tangent[3*2+2] = G. */
    CHECK(close_rel(t[1], c * nu, 1e-12) && close_rel(t[8], E / 2.5, 1e-12));

    /* State: p compression positive, eps_v compression positive. */
    size_t count = 0, w = 0;
    CHECK_OK(gm_model_state_count(m, &count));
    CHECK(count >= 4);
    double st[16];
    CHECK_OK(gm_state(p, st, 16, &w));
    CHECK(w == count);
    CHECK(close_rel(st[0], -0.5 * (s[0] + s[1]), 1e-12));
    CHECK(close_rel(st[2], -(de[0] + de[1]), 1e-12));

    /* Names: '\n'-separated, NUL-terminated, *written counts the NUL. */
    CHECK_OK(gm_state_names(m, NULL, 0, &w));
    char names[256];
    CHECK(w <= sizeof names);
    size_t w2 = 0;
    CHECK_OK(gm_state_names(m, names, sizeof names, &w2));
    CHECK(w2 == w && strlen(names) + 1 == w);
    CHECK(strncmp(names, "p\nq\n", 4) == 0);

    /* Commit then a zero increment returns the committed stress. */
    CHECK_OK(gm_commit(p));
    double s2[3];
    CHECK_OK(gm_update(p, zero, s2, t, &r));
    CHECK(memcmp(s, s2, sizeof s) == 0);
    gm_point_free(p);
    gm_model_free(m);
}

static void determinism(const char *scene, const double de[3]) {
    gm_model *m = NULL;
    CHECK_OK(gm_model_new(scene, &m));
    gm_point *p = NULL;
    CHECK_OK(gm_init_point(m, 1, &p));
    double a[3], ta[9], ra, b[3], tb[9], rb, c[3], tc[9], rc, cs[3], ts[3];
    CHECK_OK(gm_stress(p, cs));
    /* Twice the same increment: bitwise identical. */
    CHECK_OK(gm_update(p, de, a, ta, &ra));
    CHECK_OK(gm_stress(p, ts));
    CHECK(memcmp(ts, a, sizeof a) == 0); /* latest = trial */
    CHECK_OK(gm_update(p, de, b, tb, &rb));
    CHECK(memcmp(a, b, sizeof a) == 0 && memcmp(ta, tb, sizeof ta) == 0 && ra == rb);
    /* Update -> revert -> update: identical, and revert restores the committed stress. */
    CHECK_OK(gm_revert(p));
    CHECK_OK(gm_stress(p, ts));
    CHECK(memcmp(ts, cs, sizeof cs) == 0);
    CHECK_OK(gm_update(p, de, c, tc, &rc));
    CHECK(memcmp(a, c, sizeof a) == 0 && memcmp(ta, tc, sizeof ta) == 0 && ra == rc);
    /* A different increment in between does not leak into the next update. */
    const double other[3] = {-de[1], de[0], 0.5 * de[2]};
    CHECK_OK(gm_update(p, other, b, tb, &rb));
    CHECK_OK(gm_update(p, de, c, tc, &rc));
    CHECK(memcmp(a, c, sizeof a) == 0 && memcmp(ta, tc, sizeof ta) == 0);
    gm_point_free(p);
    gm_model_free(m);
}

static void save_load_continuation(void) {
    gm_model *m = NULL;
    CHECK_OK(gm_model_new(DP, &m));
    gm_point *p = NULL;
    CHECK_OK(gm_init_point(m, 3, &p));
    double s[3], t[9], r;
    const double d1[3] = {-1e-3, 5e-4, 2e-3};
    CHECK_OK(gm_update(p, d1, s, t, &r));
    CHECK_OK(gm_commit(p));
    double st[16];
    size_t w = 0;
    CHECK_OK(gm_state(p, st, 16, &w));
    CHECK(st[6] == 1.0); /* the first increment was plastic */
    /* A pending trial is not saved: save with and without it gives the same bytes. */
    size_t n = 0, n2 = 0;
    uint8_t *buf = save(p, &n);
    const double dx[3] = {1e-4, 0, 0};
    CHECK_OK(gm_update(p, dx, s, t, &r));
    uint8_t *buf2 = save(p, &n2);
    CHECK(n == n2 && memcmp(buf, buf2, n) == 0);
    CHECK_OK(gm_revert(p));

    gm_point *q = NULL;
    CHECK_OK(gm_point_load(m, buf, n, &q));
    const double steps[4][3] = {{-5e-4, 2e-4, 1e-3}, {3e-4, -6e-4, -2e-3}, {1e-5, 1e-5, 0}, {-2e-3, 0, 1e-3}};
    for (int k = 0; k < 4; k++) {
        double sp[3], tp[9], rp, sq[3], tq[9], rq;
        CHECK_OK(gm_update_tangent(p, steps[k], GM_TANGENT_CONSISTENT, sp, tp, &rp));
        CHECK_OK(gm_update_tangent(q, steps[k], GM_TANGENT_CONSISTENT, sq, tq, &rq));
        CHECK(memcmp(sp, sq, sizeof sp) == 0 && memcmp(tp, tq, sizeof tp) == 0 && rp == rq);
        CHECK_OK(gm_commit(p));
        CHECK_OK(gm_commit(q));
        double ap[16], aq[16];
        size_t wp = 0, wq = 0;
        CHECK_OK(gm_state(p, ap, 16, &wp));
        CHECK_OK(gm_state(q, aq, 16, &wq));
        CHECK(wp == wq && memcmp(ap, aq, wp * sizeof(double)) == 0);
    }
    /* Per-call tangent kinds differ on a plastic step; the stress does not. */
    double se[3], te[9], sc[3], tc[9];
    CHECK_OK(gm_update_tangent(p, d1, GM_TANGENT_ELASTIC, se, te, &r));
    CHECK_OK(gm_update_tangent(p, d1, GM_TANGENT_CONSISTENT, sc, tc, &r));
    CHECK(memcmp(se, sc, sizeof se) == 0 && memcmp(te, tc, sizeof te) != 0);
    free(buf);
    free(buf2);
    gm_point_free(p);
    gm_point_free(q);
    gm_model_free(m);
}

static void error_paths(void) {
    /* Scenes. */
    gm_model *m = (gm_model *)&m; /* sentinel: must not be overwritten on error */
    gm_model *const sentinel_m = m;
    CHECK_STATUS(gm_model_new(NULL, &m), GM_ERR_NULL_ARGUMENT);
    CHECK(last_error_contains("scene"));
    CHECK_STATUS(gm_model_new(ELASTIC, NULL), GM_ERR_NULL_ARGUMENT);
    CHECK_STATUS(gm_model_new("[law]\nkind = \"linear_elastic\"\nyoung = 1e8\npoisson = 0.3\nyoungs = 2\n", &m),
                 GM_ERR_INVALID_SCENE);
    CHECK(last_error_contains("youngs"));
    CHECK_STATUS(gm_model_new("colour = 3\n[law]\nkind = \"linear_elastic\"\nyoung = 1e8\npoisson = 0.3\n", &m),
                 GM_ERR_INVALID_SCENE);
    CHECK(last_error_contains("colour"));
    CHECK_STATUS(gm_model_new("{\"law\": {\"kind\": \"granite\"}}", &m), GM_ERR_INVALID_SCENE);
    CHECK(last_error_contains("granite"));
    CHECK_STATUS(gm_model_new("[law]\nkind = \"linear_elastic\"\nyoung = -1\npoisson = 0.3\n", &m),
                 GM_ERR_INVALID_SCENE);
    CHECK(last_error_contains("young"));
    CHECK_STATUS(gm_model_new("this is not a scene", &m), GM_ERR_INVALID_SCENE);
    CHECK(m == sentinel_m);

    /* Free of NULL. */
    gm_model_free(NULL);
    gm_point_free(NULL);

    CHECK_OK(gm_model_new(DP, &m));
    gm_point *p = (gm_point *)&p;
    gm_point *const sentinel_p = p;
    CHECK_STATUS(gm_init_point(NULL, 0, &p), GM_ERR_NULL_ARGUMENT);
    CHECK_STATUS(gm_init_point(m, 0, NULL), GM_ERR_NULL_ARGUMENT);
    CHECK(p == sentinel_p);
    CHECK_OK(gm_init_point(m, 0, &p));

    /* Give the point a non-trivial committed state and a pending trial. */
    double s[3], t[9], r;
    const double d1[3] = {-1e-3, 5e-4, 2e-3};
    CHECK_OK(gm_update(p, d1, s, t, &r));
    CHECK_OK(gm_commit(p));
    const double d2[3] = {1e-4, -1e-4, 0};
    double trial[3];
    CHECK_OK(gm_update(p, d2, trial, t, &r));
    size_t nref = 0;
    uint8_t *ref = save(p, &nref);

    double so[3], to[9], ro;
    fill(so, 3);
    fill(to, 9);
    fill(&ro, 1);
    const double good[3] = {1e-5, 0, 0};
    const double nan_inc[3] = {NAN, 0, 0};
    const double inf_inc[3] = {0, -INFINITY, 0};
    const double huge[3] = {0, 0, 2.0};
    CHECK_STATUS(gm_update(NULL, good, so, to, &ro), GM_ERR_NULL_ARGUMENT);
    CHECK(last_error_contains("point"));
    CHECK_STATUS(gm_update(p, NULL, so, to, &ro), GM_ERR_NULL_ARGUMENT);
    CHECK(last_error_contains("dstrain"));
    CHECK_STATUS(gm_update(p, good, NULL, to, &ro), GM_ERR_NULL_ARGUMENT);
    CHECK_STATUS(gm_update(p, good, so, NULL, &ro), GM_ERR_NULL_ARGUMENT);
    CHECK(last_error_contains("tangent"));
    CHECK_STATUS(gm_update(p, good, so, to, NULL), GM_ERR_NULL_ARGUMENT);
    CHECK(last_error_contains("step_ratio"));
    CHECK_STATUS(gm_update(p, nan_inc, so, to, &ro), GM_ERR_INVALID_INPUT);
    CHECK(last_error_contains("non-finite"));
    CHECK_STATUS(gm_update(p, inf_inc, so, to, &ro), GM_ERR_INVALID_INPUT);
    CHECK_STATUS(gm_update(p, huge, so, to, &ro), GM_ERR_INCREMENT_TOO_LARGE);
    CHECK(last_error_contains("exceeds"));
    CHECK_STATUS(gm_update_tangent(p, good, 7, so, to, &ro), GM_ERR_INVALID_INPUT);
    CHECK(last_error_contains("tangent_kind 7"));
    CHECK(untouched(so, 3) && untouched(to, 9) && untouched(&ro, 1));
    /* Retry advice: a smaller increment helps the too-large one, never NaN or a bad kind. */
    CHECK(gm_status_is_retryable(GM_ERR_INCREMENT_TOO_LARGE) == 1);
    CHECK(gm_status_is_retryable(GM_ERR_RVE_FAILURE) == 1);
    CHECK(gm_status_is_retryable(GM_ERR_INVALID_INPUT) == 0);
    CHECK(gm_status_is_retryable(GM_OK) == 0);
    CHECK(gm_status_is_retryable(12345) == 0);
    CHECK_STATUS(gm_commit(NULL), GM_ERR_NULL_ARGUMENT);
    CHECK_STATUS(gm_revert(NULL), GM_ERR_NULL_ARGUMENT);
    CHECK_STATUS(gm_stress(NULL, so), GM_ERR_NULL_ARGUMENT);
    CHECK_STATUS(gm_stress(p, NULL), GM_ERR_NULL_ARGUMENT);
    check_committed(p, ref, nref);
    /* The pending trial survives a failed call too. */
    double now[3];
    CHECK_OK(gm_stress(p, now));
    CHECK(memcmp(now, trial, sizeof now) == 0);

    /* Buffer too small: needed size reported, buffer not written. */
    size_t count = 0, w = 0;
    CHECK_OK(gm_model_state_count(m, &count));
    double sv[16];
    fill(sv, 16);
    CHECK_STATUS(gm_state(p, sv, count - 1, &w), GM_ERR_BUFFER_TOO_SMALL);
    CHECK(w == count && untouched(sv, 16));
    CHECK(last_error_contains("needed"));
    CHECK_STATUS(gm_state(p, sv, 16, NULL), GM_ERR_NULL_ARGUMENT);
    CHECK_STATUS(gm_state(p, NULL, 16, &w), GM_ERR_NULL_ARGUMENT);
    char names[4] = {'x', 'x', 'x', 'x'};
    CHECK_STATUS(gm_state_names(m, names, sizeof names, &w), GM_ERR_BUFFER_TOO_SMALL);
    CHECK(w > sizeof names && names[0] == 'x' && names[3] == 'x');
    uint8_t small[8] = {0};
    CHECK_STATUS(gm_point_save(p, small, sizeof small, &w), GM_ERR_BUFFER_TOO_SMALL);
    CHECK(w == nref);
    for (size_t i = 0; i < sizeof small; i++) CHECK(small[i] == 0);
    CHECK_STATUS(gm_model_state_count(m, NULL), GM_ERR_NULL_ARGUMENT);

    /* Corrupt, truncated, wrong-version, wrong-law save buffers. */
    gm_point *q = sentinel_p;
    uint8_t *bad = malloc(nref + 1);
    CHECK(bad != NULL);
    memcpy(bad, ref, nref);
    bad[nref / 2] ^= 0x01;
    CHECK_STATUS(gm_point_load(m, bad, nref, &q), GM_ERR_CORRUPT_DATA);
    CHECK(last_error_contains("checksum"));
    memcpy(bad, ref, nref);
    CHECK_STATUS(gm_point_load(m, bad, nref - 1, &q), GM_ERR_CORRUPT_DATA);
    CHECK(last_error_contains("truncated"));
    CHECK_STATUS(gm_point_load(m, bad, 5, &q), GM_ERR_CORRUPT_DATA);
    bad[0] = 'X';
    CHECK_STATUS(gm_point_load(m, bad, nref, &q), GM_ERR_CORRUPT_DATA);
    CHECK(last_error_contains("magic"));
    memcpy(bad, ref, nref);
    bad[8] = 99; /* envelope format version */
    reseal(bad, nref);
    CHECK_STATUS(gm_point_load(m, bad, nref, &q), GM_ERR_VERSION_MISMATCH);
    memcpy(bad, ref, nref);
    bad[14] ^= 0x07; /* ABI version of the writer: a different major */
    reseal(bad, nref);
    CHECK_STATUS(gm_point_load(m, bad, nref, &q), GM_ERR_VERSION_MISMATCH);
    CHECK(last_error_contains("ABI"));
    CHECK_STATUS(gm_point_load(m, NULL, nref, &q), GM_ERR_NULL_ARGUMENT);
    CHECK_STATUS(gm_point_load(NULL, ref, nref, &q), GM_ERR_NULL_ARGUMENT);
    gm_model *em = NULL;
    CHECK_OK(gm_model_new(ELASTIC, &em));
    CHECK_STATUS(gm_point_load(em, ref, nref, &q), GM_ERR_VERSION_MISMATCH);
    CHECK(last_error_contains("drucker_prager"));
    CHECK(q == sentinel_p);
    free(bad);
    check_committed(p, ref, nref);

    /* Batch argument errors write nothing. */
    gm_point *e = NULL;
    CHECK_OK(gm_init_point(em, 0, &e));
    gm_point *pts[2] = {p, NULL};
    double bd[6] = {0}, bs[6], bt[18], br[2];
    gm_status each[2] = {99, 99};
    fill(bs, 6);
    CHECK_STATUS(gm_update_batch(pts, 2, bd, bs, bt, br, each), GM_ERR_NULL_ARGUMENT);
    CHECK(last_error_contains("points[1]"));
    pts[1] = p;
    CHECK_STATUS(gm_update_batch(pts, 2, bd, bs, bt, br, each), GM_ERR_INVALID_INPUT);
    CHECK(last_error_contains("more than once"));
    CHECK_STATUS(gm_update_batch(NULL, 2, bd, bs, bt, br, each), GM_ERR_NULL_ARGUMENT);
    CHECK_STATUS(gm_update_batch(pts, 2, bd, bs, bt, br, NULL), GM_ERR_NULL_ARGUMENT);
    CHECK_STATUS(gm_commit_batch(pts, 2), GM_ERR_INVALID_INPUT);
    CHECK(each[0] == 99 && each[1] == 99 && untouched(bs, 6));
    CHECK_OK(gm_update_batch(NULL, 0, NULL, NULL, NULL, NULL, NULL));
    check_committed(p, ref, nref);

    /* gm_last_error: size query, truncation, NUL termination. */
    CHECK_STATUS(gm_update(p, huge, so, to, &ro), GM_ERR_INCREMENT_TOO_LARGE);
    size_t need = gm_last_error(NULL, 0);
    char *full = malloc(need);
    CHECK(full != NULL);
    CHECK(gm_last_error(full, need) == need && strlen(full) + 1 == need);
    CHECK(strstr(full, "gm_update") != NULL);
    char tiny[6];
    memset(tiny, 'z', sizeof tiny);
    CHECK(gm_last_error(tiny, sizeof tiny) == need);
    CHECK(tiny[5] == '\0' && strncmp(tiny, full, 5) == 0);
    free(full);

    free(ref);
    gm_point_free(e);
    gm_point_free(p);
    gm_model_free(em);
    gm_model_free(m);
}

static void status_names(void) {
    static const struct {
        gm_status code;
        const char *name;
    } table[] = {
        {GM_OK, "GM_OK"},
        {GM_ERR_NULL_ARGUMENT, "GM_ERR_NULL_ARGUMENT"},
        {GM_ERR_INVALID_SCENE, "GM_ERR_INVALID_SCENE"},
        {GM_ERR_INVALID_INPUT, "GM_ERR_INVALID_INPUT"},
        {GM_ERR_RVE_FAILURE, "GM_ERR_RVE_FAILURE"},
        {GM_ERR_BUFFER_TOO_SMALL, "GM_ERR_BUFFER_TOO_SMALL"},
        {GM_ERR_VERSION_MISMATCH, "GM_ERR_VERSION_MISMATCH"},
        {GM_ERR_CORRUPT_DATA, "GM_ERR_CORRUPT_DATA"},
        {GM_ERR_INVALID_STATE, "GM_ERR_INVALID_STATE"},
        {GM_ERR_IO, "GM_ERR_IO"},
        {GM_ERR_INTERNAL, "GM_ERR_INTERNAL"},
        {GM_ERR_INCREMENT_TOO_LARGE, "GM_ERR_INCREMENT_TOO_LARGE"},
    };
    for (size_t k = 0; k < sizeof table / sizeof table[0]; k++) {
        CHECK(strcmp(gm_status_name(table[k].code), table[k].name) == 0);
    }
    CHECK(strcmp(gm_status_name(12), "GM_UNKNOWN_STATUS") == 0);
    CHECK(strcmp(gm_status_name((gm_status)-1), "GM_UNKNOWN_STATUS") == 0);
}

static void model_outlives_points(void) {
    gm_model *m = NULL;
    CHECK_OK(gm_model_new(ELASTIC, &m));
    gm_point *p = NULL;
    CHECK_OK(gm_init_point(m, 0, &p));
    gm_model_free(m);
    const double de[3] = {1e-4, 0, 0};
    double s[3], t[9], r;
    CHECK_OK(gm_update(p, de, s, t, &r));
    gm_point *pts[1] = {p};
    gm_status each[1];
    CHECK_OK(gm_update_batch(pts, 1, de, s, t, &r, each));
    gm_point_free(p);
}

/* gm_critical_band: elasticity from the plugin is elliptic with det A = (lambda + 2 mu) mu for
 * every normal; a tangent with a negative shear stiffness is not, at the known orientation; bad
 * input is refused and leaves the output alone. */
static void critical_band(void) {
    gm_model *m = NULL;
    gm_point *p = NULL;
    CHECK_OK(gm_model_new(ELASTIC, &m));
    CHECK_OK(gm_init_point(m, 0, &p));
    double de[3] = {1e-5, -2e-5, 0.0}, s[3], t[9], r;
    CHECK_OK(gm_update(p, de, s, t, &r));
    double band[3];
    CHECK_OK(gm_critical_band(t, 1.0, band));
    const double e = 2e8, nu = 0.25, mu = e / (2 * (1 + nu)), lam = e * nu / ((1 + nu) * (1 - 2 * nu));
    CHECK(fabs(band[0] - (lam + 2 * mu) * mu) < 1e-9 * (lam + 2 * mu) * mu);
    /* x-y frame: a negative shear stiffness; the most critical normal is x (D11 > D22), so the
     * band is vertical. */
    const double soft[9] = {120e6, 30e6, 0, 30e6, 80e6, 0, 0, 0, -2e6};
    CHECK_OK(gm_critical_band(soft, 0.5, band));
    CHECK(fabs(band[0] - 120e6 * -2e6) < 1e-6 * 240e12);
    CHECK(fabs(band[1]) < 1e-12 && fabs(band[2] - 90.0) < 1e-9);
    fill(band, 3);
    CHECK_STATUS(gm_critical_band(NULL, 1.0, band), GM_ERR_NULL_ARGUMENT);
    CHECK_STATUS(gm_critical_band(soft, 1.0, NULL), GM_ERR_NULL_ARGUMENT);
    CHECK_STATUS(gm_critical_band(soft, 0.0, band), GM_ERR_INVALID_INPUT);
    CHECK(last_error_contains("step_deg"));
    CHECK_STATUS(gm_critical_band(soft, 91.0, band), GM_ERR_INVALID_INPUT);
    double bad[9];
    memcpy(bad, soft, sizeof bad);
    bad[4] = NAN;
    CHECK_STATUS(gm_critical_band(bad, 1.0, band), GM_ERR_INVALID_INPUT);
    CHECK(untouched(band, 3));
    gm_point_free(p);
    gm_model_free(m);
}

int main(void) {
    status_names();
    versions();
    exact_elasticity();
    const double small[3] = {2e-5, -1e-5, 3e-5};
    const double plastic[3] = {-1e-3, 5e-4, 2e-3};
    determinism(ELASTIC, small);
    determinism(DP, small);
    determinism(DP, plastic);
    save_load_continuation();
    error_paths();
    model_outlives_points();
    critical_band();
    puts("lifecycle: all checks passed");
    return 0;
}
