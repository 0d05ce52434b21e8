/* Poses of one frame through the sccn C ABI.
 *
 *   estimate MODEL_DIR CAMERA_JSON FRAME.ppm
 *
 * FRAME.ppm is a binary PPM (P6, 8-bit RGB) of the package's image size, e.g. made from the
 * sample frame with `convert fixtures/lmo-sample/rgb/000038.png frame.ppm` (any decoder does:
 * sccn takes pixels, not files). Prints one line per result; %.17g prints every double exactly. */
#include <stdio.h>
#include <stdlib.h>

#include "sccn.h"

static unsigned char *read_ppm(const char *path, size_t *w, size_t *h) {
    FILE *f = fopen(path, "rb");
    int maxval = 0;
    if (!f || fscanf(f, "P6 %zu %zu %d", w, h, &maxval) != 3 || maxval != 255 || fgetc(f) == EOF) {
        if (f) fclose(f);
        return NULL;
    }
    size_t n = *w * *h * 3;
    unsigned char *px = malloc(n);
    if (px && fread(px, 1, n, f) != n) {
        free(px);
        px = NULL;
    }
    fclose(f);
    return px;
}

int main(int argc, char **argv) {
    if (argc != 4) {
        fprintf(stderr, "usage: %s MODEL_DIR CAMERA_JSON FRAME.ppm\n", argv[0]);
        return 2;
    }
    size_t w = 0, h = 0;
    unsigned char *rgb = read_ppm(argv[3], &w, &h);
    if (!rgb) {
        fprintf(stderr, "error: cannot read %s as an 8-bit binary PPM\n", argv[3]);
        return 1;
    }
    SccnOptions opt = sccn_options_default();
    SccnEstimator *est = NULL;
    if (sccn_estimator_new(argv[1], argv[2], NULL, &opt, &est) != SCCN_STATUS_OK) {
        fprintf(stderr, "error: %s\n", sccn_last_error());
        free(rgb);
        return 1;
    }
    size_t cap = sccn_estimator_max_results(est), n = 0;
    SccnResult *res = calloc(cap, sizeof *res);
    SccnStatus s = sccn_estimator_estimate(est, rgb, w, h, 3 * w, res, cap, &n);
    if (s != SCCN_STATUS_OK) {
        fprintf(stderr, "error: %s\n", sccn_last_error());
    }
    for (size_t i = 0; s == SCCN_STATUS_OK && i < n; i++) {
        const SccnResult *r = &res[i];
        if (!r->present) {
            printf("obj %u %s absent\n", r->obj_id, r->name);
        } else if (!r->has_pose) {
            printf("obj %u %s no pose: %s\n", r->obj_id, r->name, r->reason);
        } else {
            printf("obj %u %s score %.17g inliers %u points %u box %u %u %u %u R", r->obj_id,
                   r->name, r->score, r->inliers, r->points, r->box_xywh[0], r->box_xywh[1],
                   r->box_xywh[2], r->box_xywh[3]);
            for (int k = 0; k < 9; k++) printf(" %.17g", r->r[k]);
            printf(" t %.17g %.17g %.17g\n", r->t[0], r->t[1], r->t[2]);
        }
    }
    free(res);
    free(rgb);
    sccn_estimator_free(est);
    return s == SCCN_STATUS_OK ? 0 : 1;
}
