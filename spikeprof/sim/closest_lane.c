#include <math.h>
/* The pruning pass of spikeprof.sim.closest_lane in C: every lane's distance_with_heading up to
   rounding (params: PARAMS doubles per lane, see closest_lane.py's LaneTable.packed), its error
   bound, and which lanes may be the closest. Writes their indexes (in lane order) to survivors and
   returns how many; a lane it cannot bound (kind 2, the wrap_to_pi seam of a circular lane, its
   centre, a non-finite value) always survives. scratch holds 2 * n doubles. */
#define PARAMS 13
static const double PI = 3.14159265358979311600, TWO_PI = 6.28318530717958623200;

static double wrap(double v) { /* numpy's ((v + pi) % 2pi) - pi: the remainder takes the divisor's sign */
    double r = fmod(v + PI, TWO_PI);
    if (r < 0) r += TWO_PI;
    return r - PI;
}

long closest_lane_prune(long n, const double *params, double x, double y, int has_heading, double h,
                        double rel_tol, double seam, double *scratch, long *survivors) {
    double *approx = scratch, *tol = scratch + n;
    const double extent = 1.0 + fabs(x) + fabs(y) + (has_heading ? fabs(h) : 0.0);
    double upper = INFINITY;
    for (long i = 0; i < n; i++) {
        const double *p = params + i * PARAMS;
        const int kind = (int)p[0];
        double dist = NAN, t = 0.0;
        if (kind == 0) { /* StraightLane / SineLane: start, direction, lateral direction, length, heading, sine */
            const double dx = x - p[1], dy = y - p[2];
            const double lon = dx * p[3] + dy * p[4];
            const double arg = p[10] * lon + p[11];
            const double lat = dx * p[5] + dy * p[6] - p[9] * sin(arg);
            dist = fabs(lat) + fmax(lon - p[7], 0.0) + fmax(-lon, 0.0);
            if (has_heading) dist += fabs(wrap(h - (p[8] + atan(p[9] * p[10] * cos(arg)))));
            const double scale = p[12] + extent;
            t = rel_tol * scale * (1.0 + fabs(p[10]) * scale);
        } else if (kind == 1) { /* CircularLane: centre, radius, start phase, direction, length */
            const double dx = x - p[1], dy = y - p[2];
            const double angle = wrap(atan2(dy, dx) - p[4]);
            const double r = hypot(dx, dy);
            if (fabs(angle) <= PI - seam && r >= seam * (1.0 + fabs(p[3]))) {
                const double lon = p[5] * angle * p[3];
                const double lat = p[5] * (p[3] - r);
                dist = fabs(lat) + fmax(lon - p[6], 0.0) + fmax(-lon, 0.0);
                if (has_heading) dist += fabs(wrap(h - (p[4] + angle + p[5] * (PI / 2))));
                t = rel_tol * (p[12] + extent);
            }
        }
        if (!isfinite(dist) || !isfinite(t)) dist = NAN;
        approx[i] = dist;
        tol[i] = t;
        if (dist == dist && dist + t < upper) upper = dist + t;
    }
    long count = 0;
    for (long i = 0; i < n; i++)
        if (approx[i] != approx[i] || approx[i] - tol[i] <= upper) survivors[count++] = i;
    return count;
}
