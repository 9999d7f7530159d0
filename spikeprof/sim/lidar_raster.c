#include <math.h>
void lidar_raster(long hits, int K, const double *distance, const double *value, const double *cosv,
                  const double *sinv, const double *decay, double step, double voxel, int crop,
                  double limit, double *grid) {
    const double half = crop / 2.0;
    int exponent;
    /* dividing by a power of two and multiplying by its inverse are the same exact operation */
    const int pow2 = frexp(voxel, &exponent) == 0.5;
    const double inverse = 1.0 / voxel;
    for (long h = 0; h < hits; h++)
        for (int k = 0; k < K; k++) {
            const double d = distance[h] + (double)k * step;
            if (!(d <= limit)) break;
            double c = d * cosv[h], r = d * sinv[h];
            if (pow2) {
                c *= inverse;
                r *= inverse;
            } else {
                c /= voxel;
                r /= voxel;
            }
            c += half;
            r += half;
            /* floor without a libm call: truncate, then step down for negative non-integers */
            const long col = (long)c - (c < (double)(long)c), row = (long)r - (r < (double)(long)r);
            if (col < 0 || col >= crop || row < 0 || row >= crop) continue;
            const double z = decay[k] * value[h];
            double *cell = grid + row * crop + col;
            if (z > *cell) *cell = z;
        }
}
