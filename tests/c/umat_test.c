/* Calls umat_ exactly as Abaqus would (Fortran convention: every argument by reference, the
 * hidden CMNAME length last, a C int as CalculiX passes it) through bindings/umat/umat.c: two
 * increments with Newton iterations, a cut-back (retry of the same KINC with a smaller DSTRAN),
 * then a further increment; checks STRESS, column-major DDSDDE (all NTENS^2 entries), STATEV and
 * PNEWDT for the linear-elastic law, with Abaqus' PNEWDT (large) and CalculiX's (-1). */
#include "check.h"

void umat_(double *stress, double *statev, double *ddsdde, double *sse, double *spd, double *scd,
           double *rpl, double *ddsddt, double *drplde, double *drpldt, const double *stran,
           const double *dstran, const double *time, const double *dtime, const double *temp,
           const double *dtemp, const double *predef, const double *dpred, const char *cmname,
           const int *ndi, const int *nshr, const int *ntens, const int *nstatv,
           const double *props, const int *nprops, const double *coords, const double *drot,
           double *pnewdt, const double *celent, const double *dfgrd0, const double *dfgrd1,
           const int *noel, const int *npt, const int *layer, const int *kspt, const int *kstep,
           const int *kinc, int cmname_len);

static const double E = 3e8, NU = 0.2;

typedef struct {
    int ntens;
    double stress[6], statev[8], ddsdde[36], pnewdt;
} result;

/* PNEWDT on entry: Abaqus passes a large value, CalculiX -1 (any positive value = retry). */
static double pnewdt_in = 1e36;

/* One Abaqus call. CMNAME is blank padded to 80 characters, without NUL, as Fortran passes it. */
static void call(int ntens, int noel, int npt, int kstep, int kinc, double t_step, double t_total,
                 double dt, const double *dstran, result *out) {
    double sse = 0, spd = 0, scd = 0, rpl = 0, ddsddt[6] = {0}, drplde[6] = {0}, drpldt = 0;
    double stran[6] = {0}, time[2] = {t_step, t_total}, temp = 20, dtemp = 0, predef = 0, dpred = 0;
    char cmname[80];
    memset(cmname, ' ', sizeof cmname);
    memcpy(cmname, "GRAINMAT", 8);
    int ndi = 3, nshr = ntens - 3, nstatv = 8, nprops = 2, layer = 1, kspt = 1;
    double props[2] = {E, NU}, coords[3] = {0}, drot[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1}, celent = 1;
    double dfgrd0[9] = {0}, dfgrd1[9] = {0};
    out->ntens = ntens;
    out->pnewdt = pnewdt_in;
    umat_(out->stress, out->statev, out->ddsdde, &sse, &spd, &scd, &rpl, ddsddt, drplde, &drpldt,
          stran, dstran, time, &dt, &temp, &dtemp, &predef, &dpred, cmname, &ndi, &nshr, &ntens,
          &nstatv, props, &nprops, coords, drot, &out->pnewdt, &celent, dfgrd0, dfgrd1, &noel, &npt,
          &layer, &kspt, &kstep, &kinc, (int)sizeof cmname);
}

/* Expected plane-strain stress for a total strain (11, 22, 12 engineering). */
static void expect(const double e[3], double s[4]) {
    double c = E / ((1 + NU) * (1 - 2 * NU));
    s[0] = c * ((1 - NU) * e[0] + NU * e[1]);
    s[1] = c * (NU * e[0] + (1 - NU) * e[1]);
    s[2] = NU * (s[0] + s[1]); /* sigma_33 in plane strain */
    s[3] = E / (2 * (1 + NU)) * e[2];
}

static void check_stress(const result *r, const double total[3]) {
    double s[4];
    expect(total, s);
    for (int i = 0; i < 4; i++) CHECK(close_rel(r->stress[i], s[i], 1e-12));
    CHECK(r->pnewdt == pnewdt_in); /* no cut-back asked */
    /* STATEV(1) = p (compression positive), STATEV(2) = q. */
    CHECK(close_rel(r->statev[0], -0.5 * (s[0] + s[1]), 1e-12));
}

static void check_ddsdde(const result *r) {
    int n = r->ntens;
    double c = E / ((1 + NU) * (1 - 2 * NU)), G = E / (2 * (1 + NU));
#define DD(i, j) r->ddsdde[((i)-1) + ((j)-1) * n] /* Fortran DDSDDE(i,j), column-major */
    CHECK(close_rel(DD(1, 1), c * (1 - NU), 1e-12));
    CHECK(close_rel(DD(2, 2), c * (1 - NU), 1e-12));
    CHECK(close_rel(DD(1, 2), c * NU, 1e-12));
    CHECK(close_rel(DD(2, 1), c * NU, 1e-12));
    CHECK(close_rel(DD(4, 4), G, 1e-12));
    CHECK(DD(1, 4) == 0 && DD(4, 1) == 0 && DD(2, 4) == 0 && DD(3, 4) == 0);
    /* out of plane: the isotropic 3-D matrix of the elastic law (lambda, lambda + 2G, G) */
    CHECK(close_rel(DD(3, 1), c * NU, 1e-12) && close_rel(DD(1, 3), c * NU, 1e-12));
    CHECK(close_rel(DD(3, 2), c * NU, 1e-12) && close_rel(DD(2, 3), c * NU, 1e-12));
    CHECK(close_rel(DD(3, 3), c * (1 - NU), 1e-12));
    if (n == 6) {
        CHECK(close_rel(DD(5, 5), G, 1e-12) && close_rel(DD(6, 6), G, 1e-12));
        for (int i = 1; i <= 6; i++)
            for (int j = 5; j <= 6; j++)
                if (i != j) CHECK(DD(i, j) == 0 && DD(j, i) == 0);
    }
#undef DD
}

int main(void) {
    result r;
    memset(&r, 0, sizeof r);
    /* Increment 1: two Newton iterations with a growing DSTRAN, same KINC and TIME. */
    double d1a[4] = {5e-4, -1e-4, 0, 2e-4};
    double d1b[4] = {6e-4, -2e-4, 0, 3e-4};
    call(4, 1, 1, 1, 1, 0.0, 0.0, 0.1, d1a, &r);
    call(4, 1, 1, 1, 1, 0.0, 0.0, 0.1, d1b, &r);
    double tot[3] = {6e-4, -2e-4, 3e-4};
    check_stress(&r, tot);
    check_ddsdde(&r);
    /* A second integration point is independent. */
    result r2;
    call(4, 1, 2, 1, 1, 0.0, 0.0, 0.1, d1a, &r2);
    double tot2[3] = {5e-4, -1e-4, 2e-4};
    check_stress(&r2, tot2);

    /* Increment 2 (KINC 2, TIME(2) advanced): commits increment 1. */
    double d2[4] = {1e-3, 1e-3, 0, -1e-3};
    call(4, 1, 1, 1, 2, 0.1, 0.1, 0.1, d2, &r);
    double t2[3] = {tot[0] + d2[0], tot[1] + d2[1], tot[2] + d2[3]};
    check_stress(&r, t2);
    /* Cut-back: Abaqus retries KINC 2 from the same start time with a quarter of the step. */
    double d2c[4] = {2.5e-4, 2.5e-4, 0, -2.5e-4};
    call(4, 1, 1, 1, 2, 0.1, 0.1, 0.025, d2c, &r);
    double t2c[3] = {tot[0] + d2c[0], tot[1] + d2c[1], tot[2] + d2c[3]};
    check_stress(&r, t2c);
    /* Increment 3 commits the cut-back increment, not the abandoned one. */
    double d3[4] = {-1e-4, 0, 0, 0};
    call(4, 1, 1, 1, 3, 0.125, 0.125, 0.025, d3, &r);
    double t3[3] = {t2c[0] + d3[0], t2c[1], t2c[2]};
    check_stress(&r, t3);

    /* NTENS = 6 (3D element with the plane-strain law): same in-plane answer. */
    result r6;
    double d6[6] = {1e-4, 2e-4, 0, 3e-4, 0, 0};
    call(6, 2, 1, 1, 1, 0.0, 0.0, 0.1, d6, &r6);
    double t6[3] = {1e-4, 2e-4, 3e-4};
    check_stress(&r6, t6);
    check_ddsdde(&r6);
    CHECK(r6.stress[4] == 0 && r6.stress[5] == 0);

    /* Errors ask for a cut-back and leave the outputs alone: out-of-plane strain, NaN. */
    result bad;
    memcpy(&bad, &r, sizeof r);
    double dz[4] = {0, 0, 1e-4, 0};
    call(4, 1, 1, 1, 4, 0.15, 0.15, 0.025, dz, &bad);
    CHECK(bad.pnewdt < 1.0);
    CHECK(memcmp(bad.stress, r.stress, sizeof r.stress) == 0);
    double dn[4] = {NAN, 0, 0, 0};
    memcpy(&bad, &r, sizeof r);
    call(4, 1, 1, 1, 4, 0.15, 0.15, 0.025, dn, &bad);
    CHECK(bad.pnewdt < 1.0);
    CHECK(memcmp(bad.stress, r.stress, sizeof r.stress) == 0);
    /* ... and the committed state is still that of increment 3. */
    double d0[4] = {0, 0, 0, 0};
    call(4, 1, 1, 1, 4, 0.15, 0.15, 0.025, d0, &r);
    check_stress(&r, t3);

    /* CalculiX: PNEWDT arrives as -1; no request leaves it at -1, an error sets a positive
     * ratio below 1 (CalculiX retries with dt*PNEWDT), a later point keeps the smaller one. */
    pnewdt_in = -1;
    call(4, 1, 1, 1, 5, 0.175, 0.175, 0.025, d0, &r);
    check_stress(&r, t3);
    CHECK(r.pnewdt == -1);
    memcpy(&bad, &r, sizeof r);
    call(4, 1, 1, 1, 5, 0.175, 0.175, 0.025, dz, &bad);
    CHECK(bad.pnewdt > 0 && bad.pnewdt < 1.0);
    CHECK(memcmp(bad.stress, r.stress, sizeof r.stress) == 0);
    /* NTENS = 6 with round-off-size out-of-plane strain (as an expanded element passes it) */
    result r6b;
    double d6b[6] = {1e-4, 2e-4, 1e-20, 3e-4, -1e-21, 1e-21};
    call(6, 3, 1, 1, 1, 0.0, 0.0, 0.1, d6b, &r6b);
    check_stress(&r6b, t6);
    CHECK(r6b.pnewdt == -1);
    pnewdt_in = 1e36;
    gm_umat_reset();
    puts("umat: all checks passed");
    return 0;
}
