#include <stdio.h>
#include "grainmat.h"

int main(void) {
    const char *scene = "[law]\nkind = \"linear_elastic\"\nyoung = 1e8\npoisson = 0.3\n";
    gm_model *model = NULL;
    gm_point *point = NULL;
    char msg[256];
    if (gm_abi_version() != GM_ABI_VERSION || gm_model_new(scene, &model) != GM_OK ||
        gm_init_point(model, 0, &point) != GM_OK) {
        gm_last_error(msg, sizeof msg);
        fprintf(stderr, "grainmat: %s\n", msg);
        return 1;
    }
    const double dstrain[3] = {-1e-3, 0.0, 0.0}; /* total increment: xx, yy, gamma_xy */
    double stress[3], tangent[9], step_ratio;    /* Pa, row-major dsigma_i/deps_j */
    gm_status st = gm_update(point, dstrain, stress, tangent, &step_ratio);
    if (st == GM_OK && step_ratio >= 1.0) gm_commit(point); /* converged: accept */
    else gm_revert(point);                                  /* retry smaller */
    printf("sxx = %g Pa, D11 = %g Pa\n", stress[0], tangent[0]);
    gm_point_free(point);
    gm_model_free(model);
    return st == GM_OK ? 0 : 1;
}
