/* Two pthreads updating different points of one shared model at once; fresh threads per call;
 * gm_last_error is per thread. */
#include <pthread.h>
#include "check.h"

static const char *DP =
    "tangent = \"consistent\"\n[law]\nkind = \"drucker_prager\"\n"
    "young = 1e8\npoisson = 0.3\nfriction_angle = 30\ncohesion = 1e4\nhardening = 1e6\n"
    "initial_stress = [-1e5, -1e5, 0]\n";

#define STEPS 2000

typedef struct {
    gm_model *model;
    int which;
    double final_stress[3];
    int fail_on_purpose;
    char err_after[256];
    int ok;
} job;

static void run_path(gm_point *p, int which, double out[3]) {
    double s[3], t[9], r;
    for (int k = 0; k < STEPS; k++) {
        double de[3] = {1e-6 * (which ? -1.0 : 0.5), 2e-7 * (double)(k % 5 - 2), 1e-6 * (which + 1)};
        CHECK_OK(gm_update(p, de, s, t, &r));
        CHECK_OK(gm_update(p, de, s, t, &r)); /* Newton-style repeat */
        CHECK_OK(gm_commit(p));
    }
    memcpy(out, s, sizeof s);
}

static void *worker(void *arg) {
    job *j = arg;
    gm_point *p = NULL;
    CHECK_OK(gm_init_point(j->model, (uint64_t)j->which, &p));
    if (j->fail_on_purpose) {
        double s[3], t[9], r;
        const double bad[3] = {NAN, 0, 0};
        CHECK_STATUS(gm_update(p, bad, s, t, &r), GM_ERR_INVALID_INPUT);
    }
    run_path(p, j->which, j->final_stress);
    gm_last_error(j->err_after, sizeof j->err_after);
    gm_point_free(p);
    j->ok = 1;
    return NULL;
}

typedef struct {
    gm_point *p;
    double de[3];
    gm_status st;
    double s[3];
} one_call;

static void *call_once(void *arg) {
    one_call *c = arg;
    double t[9], r;
    c->st = gm_update(c->p, c->de, c->s, t, &r);
    if (c->st == GM_OK) c->st = gm_commit(c->p);
    return NULL;
}

int main(void) {
    gm_model *m = NULL;
    CHECK_OK(gm_model_new(DP, &m));

    /* Reference: the two paths run sequentially on this thread. */
    double ref[2][3];
    for (int w = 0; w < 2; w++) {
        gm_point *p = NULL;
        CHECK_OK(gm_init_point(m, (uint64_t)w, &p));
        run_path(p, w, ref[w]);
        gm_point_free(p);
    }

    /* Main thread's last error before the workers run. */
    gm_point *mp = NULL;
    CHECK_OK(gm_init_point(m, 9, &mp));
    double s[3], t[9], r;
    const double huge[3] = {5.0, 0, 0};
    CHECK_STATUS(gm_update(mp, huge, s, t, &r), GM_ERR_INCREMENT_TOO_LARGE);

    job jobs[2] = {{m, 0, {0}, 1, {0}, 0}, {m, 1, {0}, 0, {0}, 0}};
    pthread_t th[2];
    for (int w = 0; w < 2; w++) CHECK(pthread_create(&th[w], NULL, worker, &jobs[w]) == 0);
    for (int w = 0; w < 2; w++) CHECK(pthread_join(th[w], NULL) == 0);
    for (int w = 0; w < 2; w++) {
        CHECK(jobs[w].ok);
        CHECK(memcmp(jobs[w].final_stress, ref[w], sizeof ref[w]) == 0);
    }
    /* Thread 0 failed on NaN: its own message. Thread 1 never failed: empty. Main: its own. */
    CHECK(strstr(jobs[0].err_after, "non-finite") != NULL);
    CHECK(jobs[1].err_after[0] == '\0');
    CHECK(last_error_contains("exceeds"));

    /* One point driven by a fresh thread per call (as CalculiX does). */
    gm_point *fresh = NULL, *seq = NULL;
    CHECK_OK(gm_init_point(m, 4, &fresh));
    CHECK_OK(gm_init_point(m, 4, &seq));
    for (int k = 0; k < 20; k++) {
        one_call c = {fresh, {-1e-4, 5e-5 * (k % 3), 2e-4}, 99, {0}};
        pthread_t tid;
        CHECK(pthread_create(&tid, NULL, call_once, &c) == 0);
        CHECK(pthread_join(tid, NULL) == 0);
        CHECK(c.st == GM_OK);
        CHECK_OK(gm_update(seq, c.de, s, t, &r));
        CHECK_OK(gm_commit(seq));
        CHECK(memcmp(s, c.s, sizeof s) == 0);
    }
    gm_point_free(fresh);
    gm_point_free(seq);
    gm_point_free(mp);
    gm_model_free(m);
    puts("threads: all checks passed");
    return 0;
}
