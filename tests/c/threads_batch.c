/* Batch calls from several host threads at once on one shared model (one rayon pool), each
 * thread with its own points, while other fresh threads update single points of the same model;
 * every result bitwise equal to a sequential reference. Written to run under ThreadSanitizer
 * as well as plainly and under ASan/UBSan. */
#include <pthread.h>
#include "check.h"

static const char *DP =
    "threads = 3\ntangent = \"consistent\"\n[law]\nkind = \"drucker_prager\"\n"
    "young = 1e8\npoisson = 0.3\nfriction_angle = 30\ncohesion = 1e4\nhardening = 1e6\n"
    "initial_stress = [-1e5, -1e5, 0]\n";

#define HOSTS 3
#define NPTS 16
#define STEPS 60
#define SINGLES 24

typedef struct {
    gm_model *model;
    int which;
    double final_stress[NPTS * 3];
    int ok;
} host_job;

static void increment(int which, int k, int step, double de[3]) {
    de[0] = 1e-5 * (double)((which + 1) * ((k % 5) - 2));
    de[1] = -2e-5 * (double)(1 + (k + step) % 3);
    de[2] = 1e-5 * (double)(which - 1);
}

/* STEPS batch increments over NPTS points: update twice (Newton-style), commit. */
static void run_batches(gm_model *m, int which, double out[NPTS * 3]) {
    gm_point *pts[NPTS];
    for (int k = 0; k < NPTS; k++) CHECK_OK(gm_init_point(m, (uint64_t)k, &pts[k]));
    double de[NPTS * 3], s[NPTS * 3], t[NPTS * 9], r[NPTS];
    gm_status each[NPTS];
    for (int step = 0; step < STEPS; step++) {
        for (int k = 0; k < NPTS; k++) increment(which, k, step, &de[3 * k]);
        CHECK_OK(gm_update_batch(pts, NPTS, de, s, t, r, each));
        CHECK_OK(gm_update_batch(pts, NPTS, de, s, t, r, each));
        CHECK_OK(gm_commit_batch(pts, NPTS));
    }
    memcpy(out, s, sizeof s);
    for (int k = 0; k < NPTS; k++) gm_point_free(pts[k]);
}

static void *host(void *arg) {
    host_job *j = arg;
    run_batches(j->model, j->which, j->final_stress);
    j->ok = 1;
    return NULL;
}

typedef struct {
    gm_model *model;
    int k;
    double s[3];
    gm_status st;
} single_job;

static void *single(void *arg) {
    single_job *j = arg;
    gm_point *p = NULL;
    j->st = gm_init_point(j->model, (uint64_t)j->k, &p);
    if (j->st != GM_OK) return NULL;
    double de[3] = {1e-5 * j->k, -3e-5, 0}, t[9], r;
    j->st = gm_update(p, de, j->s, t, &r);
    if (j->st == GM_OK) j->st = gm_commit(p);
    gm_point_free(p);
    return NULL;
}

int main(void) {
    gm_model *m = NULL;
    CHECK_OK(gm_model_new(DP, &m));

    /* Sequential references. */
    static double ref[HOSTS][NPTS * 3];
    for (int w = 0; w < HOSTS; w++) run_batches(m, w, ref[w]);
    double sref[SINGLES][3];
    for (int k = 0; k < SINGLES; k++) {
        single_job j = {m, k, {0}, GM_OK};
        single(&j);
        CHECK(j.st == GM_OK);
        memcpy(sref[k], j.s, sizeof j.s);
    }

    /* Everything at once: HOSTS batch threads and SINGLES fresh single-update threads. */
    static host_job hj[HOSTS];
    static single_job sj[SINGLES];
    pthread_t th[HOSTS], ts[SINGLES];
    for (int w = 0; w < HOSTS; w++) {
        hj[w].model = m;
        hj[w].which = w;
        CHECK(pthread_create(&th[w], NULL, host, &hj[w]) == 0);
    }
    for (int k = 0; k < SINGLES; k++) {
        sj[k].model = m;
        sj[k].k = k;
        CHECK(pthread_create(&ts[k], NULL, single, &sj[k]) == 0);
    }
    for (int w = 0; w < HOSTS; w++) CHECK(pthread_join(th[w], NULL) == 0);
    for (int k = 0; k < SINGLES; k++) CHECK(pthread_join(ts[k], NULL) == 0);
    for (int w = 0; w < HOSTS; w++) {
        CHECK(hj[w].ok);
        CHECK(memcmp(hj[w].final_stress, ref[w], sizeof ref[w]) == 0);
    }
    for (int k = 0; k < SINGLES; k++) {
        CHECK(sj[k].st == GM_OK);
        CHECK(memcmp(sj[k].s, sref[k], sizeof sref[k]) == 0);
    }
    gm_model_free(m);
    puts("threads_batch: all checks passed");
    return 0;
}
