/* Plume model: c_t + v.grad(c) = div((k + k_v) grad c) + sources on a uniform 2-D grid of square cells.
 *
 * Finite volume, cell averages c(i, j) at cell centres (x_min + (i + 1/2) dx, y_min + (j + 1/2) dx).
 * One macro step h is split into n_a advection intervals dt_a (Courant number <= COURANT); each
 * interval runs the two dimensional advection sweeps (van Leer limited, Lax-Wendroff corrected
 * upwind fluxes: TVD, so positive and without new extrema) and the diffusion of the uniform k: scheme
 * explicit, n_d 5-point sub-steps (diffusion number k dt / dx^2 <= DIFFUSION_NUMBER < 1/4: positive), or
 * scheme adi, one Peaceman-Rachford step (more only to stay positive; see adi_diffuse), the
 * order of the two parts alternating from one interval to the next (second order splitting). The
 * vessel's prop-wash k_v is advanced on a small window around the vessel only, half of dt_a before and
 * half after the uniform sub-steps, with its own sub-steps. Every sub-step time is t + (tick + 1/2) dt
 * with an integer tick. The hot loops are branch-free and compiled twice (AVX2 and baseline x86-64,
 * chosen at load time; the same operations in the same order, so the same bits). The spin-up runs in
 * slices (model_initialize_slice; a slice stops after a sub-step, so slicing changes no bit). See readme.md.
 */
#include <dlfcn.h>
#include <errno.h>
#include <limits.h>
#include <math.h>
#include <pthread.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>
#include <unistd.h>
#ifdef _OPENMP
#include <omp.h>
#endif
#include "model.h"

#pragma GCC optimize("O3", "no-trapping-math")

#define NG 2                   /* ghost layers (the limiter reads two cells upwind) */
#define COURANT 0.8            /* advective Courant number of one sweep (TVD needs <= 1) */
#define MAX_PERIODS_A_STEP 1000 /* transport periods in one step at most (more: a mistyped period) */
#define DIFFUSION_NUMBER 0.245 /* k dt / dx^2 of one diffusion sub-step (positive needs <= 1/4) */
#define SNAPSHOT_MAGIC "PLUMESN1"

enum { BOUNDARY_OPEN = 0, BOUNDARY_CLOSED = 1, BOUNDARY_PERIODIC = 2 };
enum { GHOST_ZERO, GHOST_COPY, GHOST_MIRROR, GHOST_WRAP }; /* clean inflow, outflow, wall, periodic */
enum { SCHEME_EXPLICIT = 0, SCHEME_ADI = 1 }; /* the values of the parameter `scheme` */

/* The advance of the field from t to t + h as a resumable loop: n_a advection intervals of dt_a, each an
 * advection part and a diffusion part of n_d sub-steps (order alternating); the cursor (a, part, d)
 * says what comes next, so the work can be done in slices with the same operations in the same order. */
typedef struct {
    double mass_out, mass_released; /* accumulated by advance_run() */
    int substeps;
} Tally;

typedef struct {
    double t, h, dt_a, dt, r;
    double end; /* turbulence: the end of the whole advance, done in pieces within the slices' brackets */
    int n_a, n_d;
    bool spinup, mixing, adi;
    int a, part, d; /* cursor: next interval, part of it (0, 1), diffusion sub-step of that part */
    int tries;      /* adi: steps of the interval's attempt under way (0: none), d its next step */
    int first_tries; /* adi: steps of the interval's first attempt; the next interval's first attempt is
                        this one's count halved if that attempt was kept, else the count kept (0: 1) */
    double lowest;  /* adi: the attempt's lowest value so far */
    Tally attempt;  /* adi: the attempt's masses and steps */
} Advance;

/* A segment of the level contour in the square between the centres (i, j) and (i + 1, j + 1). */
typedef struct {
    double x0, y0, x1, y1;
    int i, j;
} Segment;

/* current_file: u, v (m/s) on a rectilinear grid (x east, y north, m) at times t (s), read by load_field;
 * bilinear in space and linear in time (held beyond the grid's edges and its first and last times), and
 * the plume grid's face velocities of the advection interval under way. */
typedef struct {
    int nx, ny, nt;
    double *x, *y, *t, *u, *v; /* axes; u, v of slice k at u[(k ny + j) nx + i] */
    double *speed, *strain;    /* per slice: the largest |(u, v)| at a node, |du/dx| or |dv/dy| in a cell */
    double *slice_u[2], *slice_v[2]; /* the plume faces' u (x faces) and v (y faces) of slices k0, k0 + 1 */
    int k0;                    /* the bracket held in slice_* (-1: none) */
    double *nu_x, *nu_y;       /* the interval's Courant numbers: x faces (nx + 1) ny, y faces nx (ny + 1) */
    double nu_t, nu_dt;        /* the time and interval length they are for (NAN: none) */
    bool moves_x, moves_y;     /* some face of the axis has a velocity in a slice held */
    bool steady;               /* the two slices held are equal (the Courant numbers depend on dt only) */
    /* turbulence with the uniform current: the Courant numbers made in the sweeps from two slices of the
     * faces' perturbation, nu = (w + s0 + a (s1 - s0)) dt / dx (blend[axis][0], [1]; NULL: nu_x, nu_y);
     * blend_inverse: 1 / dx when it is exact (dx a power of two: then x / dx is x (1 / dx) to the bit), else 0 */
    const double *blend[2][2];
    double blend_w[2], blend_a, blend_dt, blend_dx, blend_inverse;
    signed char *sign_x, *sign_y; /* per row of x faces (ny) and row of y faces (ny + 1): 1 all >= 0, -1 all
                                     < 0, 0 mixed (the interval's Courant numbers) */
    int *cell_x[2], *cell_y[2];   /* the file's cell of each face column / row: [0] x faces (nx + 1) and
                                     centres (nx) along x, [1] centres (ny) and y faces (ny + 1) along y */
    double *weight_x[2], *weight_y[2]; /* and the weights beyond it */
    double side_out[4];        /* the sum of the outward normal velocity over each side: W, E, S, N */
} CurrentField;

typedef struct Plume {
    int nx, ny, stride; /* stride = nx + 2 NG */
    double dx, xc0, yc0; /* cell size and centre of cell (0, 0) */
    double *c, *w;       /* padded field and work array, (nx + 2 NG) * (ny + 2 NG) */
    double *z;           /* second work array (scheme adi) */
    double *lines;       /* the ADI line factors: 3 nx for x, 3 ny for y */
    double *scratch;     /* one line for a deposit's solve or the rows' sums, max(nx, ny) */
    double *thread_flux; /* the threads' face fluxes, thread_flux_size each */
    double *block_out;   /* the outflow of each block of a threaded sweep */
    size_t thread_flux_size;
    int advect_width;    /* columns per block of a threaded sweep along y */
    int threads;
    double *flux;        /* 2 (nx + 1) face fluxes of the sweeps */
    int window;          /* largest side (cells) of the vessel-mixing window */
    int mix_i0, mix_j0, mix_nw, mix_mw, mix_n; /* the window's first cell, size and sub-step count */
    double *mix_old, *mix_east, *mix_north;    /* window values and face coefficients, window^2 each */
    FILE *snapshot;
    long next_frame;
    long next_period;    /* transport_period > 0: the next period of transport to do */
    bool warned_source;
    bool warned_outside;  /* the first point sampled outside the domain was logged */
    Advance spinup;      /* the spin-up, run in slices by model_initialize_slice */
    bool spinning, ready; /* spin-up under way; initial field complete */
    bool snapshot_failed; /* the snapshot file could not be opened when a state was restored */
    /* the `level` contour (marching squares on the cell centres), rebuilt whenever the field changes */
    Segment *segments;   /* its segments, each tagged with its square */
    int n_segments, segment_capacity;
    unsigned char *flags; /* two rows of c >= level, nx + 8 each */
    bool contour_stale;   /* the whole field changed since the last build */
    bool window_stale;    /* only the prop-wash window changed: its squares are rebuilt */
    int stale_i0, stale_j0, stale_i1, stale_j1; /* those squares (lower-left corners), inclusive */
    CurrentField *field;  /* current_file's field (NULL: the uniform current of current_u0, current_v0) */
    /* land_file: the land cells (1) of the grid, nx ny bytes row after row (NULL: no land), and each face's
     * openness (1 water on both sides, 0 a side on land; an edge face: its cell's): x faces (nx + 1) ny,
     * y faces nx (ny + 1) */
    unsigned char *land;
    double *open_x, *open_y;
    double *line_work;    /* land: one line of the masked solves' factors, max(nx, ny) */
    bool warned_land;     /* the first point sampled on land was logged */
    bool warned_source_land;
    struct Turbulence *turb; /* turbulence: the kinematic-simulation perturbation (NULL: off) */
    struct WashParcel *parcels; /* wash: the jets' parcels, a ring of wash_parcels (NULL: off) */
    int parcel_head, parcel_count; /* the oldest parcel's slot and how many are alive */
    double wash_clock;    /* wash: time since the last emission (s) */
    double *wash_weight;  /* wash: one parcel's footprint weights, (2 reach + 1)^2 at most */
    int wash_reach;       /* wash: the widest footprint's half side (cells) */
} Plume;


#define AT(p, i, j) ((size_t)((j) + NG) * (size_t)(p)->stride + (size_t)((i) + NG))
#define LAND(p, i, j) ((p)->land[(size_t)(j) * (size_t)(p)->nx + (size_t)(i)])

static void field_changed(Plume *p, bool window);
static void region_changed(Plume *p, int i0, int j0, int i1, int j1);
static int first_on_land(const ModelInstance *m, const Plume *p, int *count);
static void point_name(int n, char *what, size_t size);

static void *allocate(ModelInstance *m, size_t n, size_t size) { return m->callbacks.allocateMemory(n, size); }

static void current_at(const ModelInstance *m, double t, double *u, double *v) {
    double angle = m->r[R_current_turn_rate] * (t - m->start_time);
    double ca = cos(angle), sa = sin(angle);
    *u = ca * m->r[R_current_u0] - sa * m->r[R_current_v0];
    *v = sa * m->r[R_current_u0] + ca * m->r[R_current_v0];
}

/* ------------------------------------------------------------------- current_file ---- */

/* The cell of axis a (n points, increasing) holding q and the weight beyond its first point: i in
 * [0, n - 2], w in [0, 1] (held at the ends: w = 0 before a[0], 1 after a[n - 1]). */
static void axis_cell(const double *a, int n, double q, int *i, double *w) {
    if (n < 2 || !(q > a[0])) {
        *i = 0, *w = 0;
        return;
    }
    if (q >= a[n - 1]) {
        *i = n - 2, *w = 1;
        return;
    }
    int lo = 0, hi = n - 1; /* a[lo] < q < a[hi] */
    while (hi - lo > 1) {
        int mid = (lo + hi) / 2;
        if (a[mid] <= q) lo = mid;
        else hi = mid;
    }
    *i = lo, *w = (q - a[lo]) / (a[lo + 1] - a[lo]);
}

/* Bilinear value of the node values g (one slice) at the cell (i, j) with weights (wx, wy), written as
 * a + w (b - a) so that equal node values give that value exactly (a uniform field is exact). */
static double bilinear(const CurrentField *f, const double *g, int i, int j, double wx, double wy) {
    int nx = f->nx, i1 = f->nx > 1 ? i + 1 : i;
    const double *row0 = g + (size_t)j * nx, *row1 = f->ny > 1 ? row0 + nx : row0;
    double low = row0[i] + wx * (row0[i1] - row0[i]), high = row1[i] + wx * (row1[i1] - row1[i]);
    return low + wy * (high - low);
}

/* The slice k0 and the weight a of time t: linear between slices k0 and k0 + 1, held outside. */
static void time_bracket(const CurrentField *f, double t, int *k0, double *a) {
    axis_cell(f->t, f->nt, t, k0, a);
    if (f->nt < 2) *k0 = 0, *a = 0;
}

/* The field's (u, v) at (x, y) and time t (NAN at a point that is not finite). */
static void field_velocity(const CurrentField *f, double x, double y, double t, double *u, double *v) {
    if (!isfinite(x) || !isfinite(y)) {
        *u = *v = NAN;
        return;
    }
    int i, j, k;
    double wx, wy, a;
    axis_cell(f->x, f->nx, x, &i, &wx);
    axis_cell(f->y, f->ny, y, &j, &wy);
    time_bracket(f, t, &k, &a);
    size_t slice = (size_t)f->nx * f->ny;
    int k1 = k + 1 < f->nt ? k + 1 : k;
    double u0 = bilinear(f, f->u + k * slice, i, j, wx, wy), u1 = bilinear(f, f->u + k1 * slice, i, j, wx, wy);
    double v0 = bilinear(f, f->v + k * slice, i, j, wx, wy), v1 = bilinear(f, f->v + k1 * slice, i, j, wx, wy);
    *u = u0 + a * (u1 - u0);
    *v = v0 + a * (v1 - v0);
}

/* The current at (x, y) and time t: the file's field, or the uniform turning current. */
static void current_at_point(const ModelInstance *m, const CurrentField *f, double x, double y, double t, double *u,
                             double *v) {
    if (f) field_velocity(f, x, y, t, u, v);
    else current_at(m, t, u, v);
}

/* The node values of one slice at the plume's faces: u at the x faces (x_min + i dx, centre row j),
 * (nx + 1) ny, and v at the y faces (centre column i, y_min + j dx), nx (ny + 1). */
static void slice_to_faces(const CurrentField *f, int nx, int ny, int k, double *fu, double *fv) {
    size_t slice = (size_t)f->nx * f->ny;
    const double *u = f->u + k * slice, *v = f->v + k * slice;
    for (int j = 0; j < ny; j++)
        for (int i = 0; i <= nx; i++)
            fu[(size_t)j * (nx + 1) + i] = bilinear(f, u, f->cell_x[0][i], f->cell_y[0][j], f->weight_x[0][i],
                                                    f->weight_y[0][j]);
    for (int j = 0; j <= ny; j++)
        for (int i = 0; i < nx; i++)
            fv[(size_t)j * nx + i] = bilinear(f, v, f->cell_x[1][i], f->cell_y[1][j], f->weight_x[1][i],
                                              f->weight_y[1][j]);
}

/* Whether any value of a slice's faces is not 0. */
static bool any_nonzero(const double *a, size_t n) {
    for (size_t q = 0; q < n; q++)
        if (a[q] != 0) return true;
    return false;
}

/* The interval's Courant numbers of n faces: the slices' values blended in time, times dt / dx (in this
 * order: the uniform current's u * dt / dx to the bit). */
__attribute__((target_clones("avx2", "default")))
static void blend_faces(double *restrict nu, const double *restrict s0, const double *restrict s1, size_t n,
                        double a, double dt, double dx) {
    for (size_t q = 0; q < n; q++) nu[q] = (s0[q] + a * (s1[q] - s0[q])) * dt / dx;
}

/* The sign of each of `lines` rows of `n` faces in both slices: 1 all >= 0, -1 all < 0, 0 mixed. A blend
 * s0 + a (s1 - s0), 0 <= a <= 1, lies between s0 and s1 in floating point too (each rounding is
 * monotonic and the ends are representable), and so do its Courant numbers: the rows keep the sign. */
static void line_signs(signed char *sign, const double *s0, const double *s1, int lines, int n) {
    for (int l = 0; l < lines; l++) {
        const double *r0 = s0 + (size_t)l * n, *r1 = s1 + (size_t)l * n;
        int forward = 0;
        for (int q = 0; q < n; q++) forward += (r0[q] >= 0) + (r1[q] >= 0);
        sign[l] = forward == 2 * n ? 1 : (forward == 0 ? -1 : 0);
    }
}

/* The largest node speed and cell strain over the slices that the times [t0, t1] interpolate between:
 * bilinear and linear interpolation are convex combinations of node values, so no face's |u| or |v|
 * exceeds the speed, and the difference of u (v) between the two x (y) faces of a plume cell is at
 * most the strain times dx. */
static void field_bounds(const CurrentField *f, double t0, double t1, double *speed, double *strain) {
    int k0, k1;
    double a;
    time_bracket(f, t0, &k0, &a);
    time_bracket(f, t1, &k1, &a);
    k1 = k1 + 1 < f->nt ? k1 + 1 : k1;
    *speed = 0, *strain = 0;
    for (int k = k0; k <= k1; k++) {
        *speed = f->speed[k] > *speed ? f->speed[k] : *speed;
        *strain = f->strain[k] > *strain ? f->strain[k] : *strain;
    }
}

/* ------------------------------------------------------------------------- ghost cells ---- */

static int side_mode(int boundary, double normal_velocity) {
    if (boundary == BOUNDARY_PERIODIC) return GHOST_WRAP;
    if (boundary == BOUNDARY_CLOSED) return GHOST_MIRROR;
    return normal_velocity > 0 ? GHOST_COPY : GHOST_ZERO; /* outflow: zero gradient; else clean */
}

/* Fill the NG ghosts before cell 0 and after cell n - 1 of a line whose cells are s apart. */
static void fill_line(double *line, int n, ptrdiff_t s, int mode_low, int mode_high) {
    for (int g = 1; g <= NG; g++) {
        double low, high;
        switch (mode_low) {
            case GHOST_ZERO: low = 0; break;
            case GHOST_COPY: low = line[0]; break;
            case GHOST_MIRROR: low = line[(g - 1) * s]; break;
            default: low = line[(n - g) * s]; break;
        }
        switch (mode_high) {
            case GHOST_ZERO: high = 0; break;
            case GHOST_COPY: high = line[(n - 1) * s]; break;
            case GHOST_MIRROR: high = line[(n - g) * s]; break;
            default: high = line[(g - 1) * s]; break;
        }
        line[-g * s] = low;
        line[(n - 1 + g) * s] = high;
    }
}

static void fill_x_ghosts(const Plume *p, double *f, int west, int east) {
    for (int j = 0; j < p->ny; j++) fill_line(f + AT(p, 0, j), p->nx, 1, west, east);
}

static void fill_y_ghosts(const Plume *p, double *f, int south, int north) {
    for (int i = 0; i < p->nx; i++) fill_line(f + AT(p, i, 0), p->ny, p->stride, south, north);
}

/* The ghosts of p->c by the outward normal velocity of each side (west, east, south, north). */
static void fill_ghosts(Plume *p, int boundary, const double out[4]) {
    fill_x_ghosts(p, p->c, side_mode(boundary, out[0]), side_mode(boundary, out[1]));
    fill_y_ghosts(p, p->c, side_mode(boundary, out[2]), side_mode(boundary, out[3]));
}

/* current_file: the Courant numbers nu = u dt / dx of every face for the interval of length dt around t
 * (the slices' face values held while t stays in their bracket), whether an axis moves at all, and the
 * outward flow of each side (its sign sets the side's ghosts for the diffusion, as the uniform current's
 * sign does). */
static void field_faces(Plume *p, double t, double dt) {
    CurrentField *f = p->field;
    if (t == f->nu_t && dt == f->nu_dt) return;
    int nx = p->nx, ny = p->ny, k0;
    double a;
    size_t count_x = (size_t)(nx + 1) * ny, count_y = (size_t)nx * (ny + 1);
    time_bracket(f, t, &k0, &a);
    if (k0 != f->k0) {
        int k1 = k0 + 1 < f->nt ? k0 + 1 : k0;
        if (f->k0 >= 0 && k0 == f->k0 + 1) { /* the next bracket: its first slice is the last one's second */
            double *u = f->slice_u[0], *v = f->slice_v[0];
            f->slice_u[0] = f->slice_u[1], f->slice_v[0] = f->slice_v[1];
            f->slice_u[1] = u, f->slice_v[1] = v;
        } else {
            slice_to_faces(f, nx, ny, k0, f->slice_u[0], f->slice_v[0]);
        }
        slice_to_faces(f, nx, ny, k1, f->slice_u[1], f->slice_v[1]);
        f->k0 = k0;
        f->moves_x = any_nonzero(f->slice_u[0], count_x) || any_nonzero(f->slice_u[1], count_x);
        f->moves_y = any_nonzero(f->slice_v[0], count_y) || any_nonzero(f->slice_v[1], count_y);
        line_signs(f->sign_x, f->slice_u[0], f->slice_u[1], ny, nx + 1);
        line_signs(f->sign_y, f->slice_v[0], f->slice_v[1], ny + 1, nx);
        f->steady = !memcmp(f->slice_u[0], f->slice_u[1], count_x * sizeof(double))
                    && !memcmp(f->slice_v[0], f->slice_v[1], count_y * sizeof(double));
        f->nu_dt = NAN;
    }
    if (f->steady && dt == f->nu_dt) { /* equal slices: s0 + a (s1 - s0) is s0 at any a */
        f->nu_t = t;
        return;
    }
    blend_faces(f->nu_x, f->slice_u[0], f->slice_u[1], count_x, a, dt, p->dx);
    blend_faces(f->nu_y, f->slice_v[0], f->slice_v[1], count_y, a, dt, p->dx);
    double out[4] = {0, 0, 0, 0};
    for (int j = 0; j < ny; j++) out[0] -= f->nu_x[(size_t)j * (nx + 1)], out[1] += f->nu_x[(size_t)j * (nx + 1) + nx];
    for (int i = 0; i < nx; i++) out[2] -= f->nu_y[i], out[3] += f->nu_y[(size_t)ny * nx + i];
    memcpy(f->side_out, out, sizeof out);
    f->nu_t = t, f->nu_dt = dt;
}

/* The advection's ghosts with a current_file: each line's end by the sign of its own end face. */
static void fill_ghosts_field(Plume *p, const CurrentField *f, int boundary) {
    int nx = p->nx, ny = p->ny;
    for (int j = 0; j < ny; j++) {
        const double *nu = f->nu_x + (size_t)j * (nx + 1);
        fill_line(p->c + AT(p, 0, j), nx, 1, side_mode(boundary, -nu[0]), side_mode(boundary, nu[nx]));
    }
    for (int i = 0; i < nx; i++)
        fill_line(p->c + AT(p, i, 0), ny, p->stride, side_mode(boundary, -f->nu_y[i]),
                  side_mode(boundary, f->nu_y[(size_t)ny * nx + i]));
}

/* --------------------------------------------------------------------------- advection ---- */

/* Branch-free (the division only where it is safe) so the loops below vectorise. */
static inline double van_leer(double a, double b) {
    double prod = a * b, sum = a + b;
    double den = prod > 0 ? sum : 1;
    double q = 2 * prod / den;
    return prod > 0 ? q : 0;
}

/* Courant-number-scaled fluxes f[q] through the faces between base[q - s] and base[q], q < count. */
static inline __attribute__((always_inline)) void face_fluxes(double *restrict f, const double *base, ptrdiff_t s,
                                                              int count, double nu) {
    if (nu >= 0) {
        double half = 0.5 * (1 - nu);
        for (int q = 0; q < count; q++) {
            double up = base[q - s];
            f[q] = nu * (up + half * van_leer(up - base[q - 2 * s], base[q] - up));
        }
    } else {
        double half = 0.5 * (1 + nu);
        for (int q = 0; q < count; q++) {
            double up = base[q];
            f[q] = nu * (up + half * van_leer(up - base[q + s], base[q - s] - up));
        }
    }
}

/* face_fluxes with a Courant number per face (current_file), nu[q] for the face of f[q], on a line whose
 * faces all have the sign `sign` (1: >= 0, -1: < 0) or not (0): the same operations as face_fluxes for
 * each face's sign (1 - |nu| is 1 + nu for nu < 0 to the bit), so a uniform field gives face_fluxes'
 * bits. */
static inline __attribute__((always_inline)) void face_fluxes_field(double *restrict f, const double *base,
                                                                    ptrdiff_t s, int count, const double *nu,
                                                                    int sign) {
    if (sign > 0) {
        for (int q = 0; q < count; q++) {
            double up = base[q - s];
            f[q] = nu[q] * (up + 0.5 * (1 - nu[q]) * van_leer(up - base[q - 2 * s], base[q] - up));
        }
        return;
    }
    if (sign < 0) {
        for (int q = 0; q < count; q++) {
            double up = base[q];
            f[q] = nu[q] * (up + 0.5 * (1 + nu[q]) * van_leer(up - base[q + s], base[q - s] - up));
        }
        return;
    }
    for (int q = 0; q < count; q++) {
        double n = nu[q];
        bool forward = n >= 0;
        double up = forward ? base[q - s] : base[q];
        double far = forward ? base[q - 2 * s] : base[q + s];
        double down = forward ? base[q] : base[q - s];
        double half = 0.5 * (1 - fabs(n));
        f[q] = n * (up + half * van_leer(up - far, down - up));
    }
}

/* x dt / dx, or with `exact` (a constant where inlined) x dt (1 / dx), `inverse` = 1 / dx exact: the same value
 * without a division. */
static inline __attribute__((always_inline)) double courant(double x, double dt, double dx, double inverse,
                                                            bool exact) {
    return exact ? x * dt * inverse : x * dt / dx;
}

/* face_fluxes_field with the Courant numbers made from two slices: nu = (w + s0 + a (s1 - s0)) dt / dx (the
 * formula of blend_turbulence, so the same values as with them stored). */
static inline __attribute__((always_inline)) void face_fluxes_blend(double *restrict f, const double *base,
                                                                    ptrdiff_t s, int count, const double *s0,
                                                                    const double *s1, double w, double a,
                                                                    double dt, double dx, double inverse,
                                                                    bool exact, int sign) {
    if (sign > 0) {
        for (int q = 0; q < count; q++) {
            double nu = courant(w + (s0[q] + a * (s1[q] - s0[q])), dt, dx, inverse, exact), up = base[q - s];
            f[q] = nu * (up + 0.5 * (1 - nu) * van_leer(up - base[q - 2 * s], base[q] - up));
        }
        return;
    }
    if (sign < 0) {
        for (int q = 0; q < count; q++) {
            double nu = courant(w + (s0[q] + a * (s1[q] - s0[q])), dt, dx, inverse, exact), up = base[q];
            f[q] = nu * (up + 0.5 * (1 + nu) * van_leer(up - base[q + s], base[q - s] - up));
        }
        return;
    }
    for (int q = 0; q < count; q++) {
        double n = courant(w + (s0[q] + a * (s1[q] - s0[q])), dt, dx, inverse, exact);
        bool forward = n >= 0;
        double up = forward ? base[q - s] : base[q];
        double far = forward ? base[q - 2 * s] : base[q + s];
        double down = forward ? base[q] : base[q - s];
        double half = 0.5 * (1 - fabs(n));
        f[q] = n * (up + half * van_leer(up - far, down - up));
    }
}

/* The fluxes of `count` faces of an axis from face `offset` on: stored Courant numbers or made from slices. */
static inline __attribute__((always_inline)) void faces_fluxes(double *restrict f, const double *base, ptrdiff_t s,
                                                               int count, const CurrentField *faces, int axis,
                                                               size_t offset, int sign) {
    if (faces->blend[axis][0] && faces->blend_inverse != 0) /* the loops compiled with and without the division */
        face_fluxes_blend(f, base, s, count, faces->blend[axis][0] + offset, faces->blend[axis][1] + offset,
                          faces->blend_w[axis], faces->blend_a, faces->blend_dt, faces->blend_dx,
                          faces->blend_inverse, true, sign);
    else if (faces->blend[axis][0])
        face_fluxes_blend(f, base, s, count, faces->blend[axis][0] + offset, faces->blend[axis][1] + offset,
                          faces->blend_w[axis], faces->blend_a, faces->blend_dt, faces->blend_dx, 0, false, sign);
    else face_fluxes_field(f, base, s, count, (axis == 0 ? faces->nu_x : faces->nu_y) + offset, sign);
}

/* land_file: no flux through a face with land on a side (f[q] times its openness, 0 or 1). */
static inline __attribute__((always_inline)) void close_faces(double *restrict f, const double *restrict open,
                                                              int count) {
    for (int q = 0; q < count; q++) f[q] *= open[q];
}

static void swap_fields(Plume *p) {
    double *t = p->c;
    p->c = p->w;
    p->w = t;
}

/* Rows j0 <= j < j1 of a sweep along x from p->c into p->w, with the faces in f (nx + 1); returns the
 * sum of the outflows (Courant-number scaled). `faces`: a current_file's Courant number of each face
 * (nu_x, (nx + 1) a row) and each row's sign, else (NULL) nu for all. */
static inline __attribute__((always_inline)) double advect_rows(Plume *p, double nu, const CurrentField *faces,
                                                                int boundary, int j0, int j1, double *f) {
    int n = p->nx;
    double out = 0;
    for (int line = j0; line < j1; line++) {
        const double *src = p->c + AT(p, 0, line);
        double *dst = p->w + AT(p, 0, line);
        if (faces) faces_fluxes(f, src, 1, n + 1, faces, 0, (size_t)line * (n + 1), faces->sign_x[line]);
        else face_fluxes(f, src, 1, n + 1, nu);
        if (boundary == BOUNDARY_CLOSED) f[0] = f[n] = 0;
        if (p->open_x) close_faces(f, p->open_x + (size_t)line * (n + 1), n + 1);
        out += f[n] - f[0];
        for (int i = 0; i < n; i++) dst[i] = src[i] - (f[i + 1] - f[i]);
    }
    return out;
}

/* Columns i0 <= i < i1 of a sweep along y, row after row of faces (bottom and top, i1 - i0 each);
 * `faces` as for advect_rows (nu_y: nx a row of faces, ny + 1 rows). */
static inline __attribute__((always_inline)) double advect_columns(Plume *p, double nu, const CurrentField *faces,
                                                                   int boundary, int i0, int i1, double *bottom,
                                                                   double *top) {
    int count = i1 - i0, n = p->ny;
    ptrdiff_t along = p->stride;
    double out = 0;
    if (faces) faces_fluxes(bottom, p->c + AT(p, i0, 0), along, count, faces, 1, (size_t)i0, faces->sign_y[0]);
    else face_fluxes(bottom, p->c + AT(p, i0, 0), along, count, nu);
    if (boundary == BOUNDARY_CLOSED) memset(bottom, 0, sizeof(double) * (size_t)count);
    if (p->open_y) close_faces(bottom, p->open_y + i0, count);
    for (int i = 0; i < count; i++) out -= bottom[i];
    for (int j = 0; j < n; j++) {
        const double *src = p->c + AT(p, i0, j);
        double *dst = p->w + AT(p, i0, j);
        if (faces)
            faces_fluxes(top, src + along, along, count, faces, 1, (size_t)(j + 1) * p->nx + i0, faces->sign_y[j + 1]);
        else face_fluxes(top, src + along, along, count, nu);
        if (p->open_y) close_faces(top, p->open_y + (size_t)(j + 1) * p->nx + i0, count);
        if (j == n - 1) {
            if (boundary == BOUNDARY_CLOSED) memset(top, 0, sizeof(double) * (size_t)count);
            for (int i = 0; i < count; i++) out += top[i];
        }
        for (int i = 0; i < count; i++) dst[i] = src[i] - (top[i] - bottom[i]);
        double *t = bottom;
        bottom = top;
        top = t;
    }
    return out;
}

/* One sweep along x (axis 0) or y (axis 1) with Courant number nu (or those of `faces`); returns the
 * mass that left. */
__attribute__((target_clones("avx2", "default")))
static double advect(Plume *p, int axis, double nu, const CurrentField *faces, int boundary) {
    double out = axis == 0 ? advect_rows(p, nu, faces, boundary, 0, p->ny, p->flux)
                           : advect_columns(p, nu, faces, boundary, 0, p->nx, p->flux, p->flux + (p->nx + 1));
    swap_fields(p);
    return boundary == BOUNDARY_OPEN ? out * p->dx * p->dx : 0;
}

#define ADVECT_ROWS 16         /* rows per block of a threaded sweep along x */
#define ADVECT_COLUMNS 256     /* most columns per block of a threaded sweep along y */
#define THREADED_CELLS 1000000 /* grids from this size use the threads (below, a step is too short for them) */

/* Columns per block of a threaded sweep along y: an even number of blocks of about equal width (two
 * threads get equal shares), set by the grid alone (the results do not depend on the thread count). */
static int advect_width(int nx) {
    int blocks = (nx + ADVECT_COLUMNS - 1) / ADVECT_COLUMNS;
    if (blocks > 1 && blocks % 2) blocks++;
    int width = ((nx + blocks - 1) / blocks + 3) / 4 * 4;
    return width < ADVECT_COLUMNS ? width : ADVECT_COLUMNS;
}

/* Block b of a sweep (scheme adi), faces in f; returns its outflow sum. */
__attribute__((target_clones("avx2", "default")))
static double advect_block(Plume *p, int axis, double nu, const CurrentField *faces, int boundary, int b,
                           double *f) {
    if (axis == 0) {
        int j1 = (b + 1) * ADVECT_ROWS < p->ny ? (b + 1) * ADVECT_ROWS : p->ny;
        return advect_rows(p, nu, faces, boundary, b * ADVECT_ROWS, j1, f);
    }
    int w = p->advect_width, i1 = (b + 1) * w < p->nx ? (b + 1) * w : p->nx;
    return advect_columns(p, nu, faces, boundary, b * w, i1, f, f + ADVECT_COLUMNS);
}

/* advect() in blocks shared among the threads (scheme adi): the blocks and the order of the sum of their
 * outflows do not depend on the thread count, so neither do the results. */
static double advect_threaded(Plume *p, int axis, double nu, const CurrentField *faces, int boundary) {
    int blocks = axis == 0 ? (p->ny + ADVECT_ROWS - 1) / ADVECT_ROWS : (p->nx + p->advect_width - 1) / p->advect_width;
    bool threaded = p->threads > 1 && (double)p->nx * p->ny >= THREADED_CELLS;
#pragma omp parallel for schedule(static) num_threads(p->threads) if (threaded)
    for (int b = 0; b < blocks; b++) {
#ifdef _OPENMP
        double *f = p->thread_flux + (size_t)omp_get_thread_num() * p->thread_flux_size;
#else
        double *f = p->thread_flux;
#endif
        p->block_out[b] = advect_block(p, axis, nu, faces, boundary, b, f);
    }
    double out = 0;
    for (int b = 0; b < blocks; b++) out += p->block_out[b];
    swap_fields(p);
    return boundary == BOUNDARY_OPEN ? out * p->dx * p->dx : 0;
}

/* ------------------------------------------------------------------------ turbulence ---- */

/* One slice of the perturbation: the faces' u (x faces) and v (y faces), each row's least and largest value
 * (range: low_x, high_x, ny each; low_y, high_y, ny + 1 each), the largest face |u|, |v| (speed), |du|/dx, |dv|/dx
 * (strain) and |discrete divergence| (1/s). */
typedef struct {
    double *u, *v, *range;
    double speed, strain, divergence;
} Slice;

/* The work arrays of computing a slice: psi at the corners ((nx + 1) x rows), per thread of the slice's
 * OpenMP team the modes' A cos(ky y + theta), A sin(...) at PSI_ROWS rows, the modes' cos, sin(theta) of the
 * slice's time (2 n) and the largest values per block of cell rows (3 each). */
typedef struct {
    double *psi, *row_c, *time_c, *block_max;
} SliceWork;

/* The slice of the bracket after the one held, computed ahead on a thread of its own (p->threads > 1, below
 * THREADED_CELLS, the slice at least AHEAD_MODE_CORNERS): the step takes it when it gets there. The thread
 * sleeps between slices (a condition variable, no spinning); its slice is computed by the same operations as
 * one computed in the step, so the results do not depend on it. */
typedef struct {
    bool running;     /* the thread exists (in process `pid`: a fork's child has not got it) */
    pid_t pid;
    pthread_t thread;
    pthread_mutex_t lock;
    pthread_cond_t wake, done;
    bool busy, quit;  /* a slice under way; the thread is to end */
    long k;           /* the slice in `slice` or under way (LONG_MIN: none) */
    Slice slice;
    SliceWork work;
    const struct Plume *p;
} Ahead;

/* Kinematic simulation (Fung, Hunt et al. 1992) in 2-D: a stream function of N Fourier modes
 * psi(x, t) = sum_n A_n cos(k_n . (x - D t) + omega_n t + phi_n), D the drift of the eddies' frame, with
 * the mode energies A_n^2 k_n^2 / 4 = E(k_n) dk_n of a Kolmogorov spectrum E ~ k^-5/3 between k_min and
 * k_max (geometric spacing, dk_n = k_n ln(k_max / k_min) / N) summing to turbulence_rms^2, and omega_n =
 * lambda sqrt(k_n^3 E(k_n)). The advection takes its velocity at the faces as differences of psi at the
 * cell corners, u = (psi_NW... ) / dx (so every cell's discrete divergence cancels), at slice times
 * n * update and linear in time between (a blend of divergence-free fields is one). The modes come from
 * splitmix64 of the seed (the same draws in plumecosim.physics.turbulence). */
typedef struct Turbulence {
    int n;
    double *kx, *ky, *amp, *rate; /* per mode: wavevector, amplitude A_n, rate of its phase (omega - k.D) */
    double *phase;
    double update;
    double *cos_x, *sin_x;        /* per mode, at the corners' x (nx + 1): cos, sin(kx x) */
    double *cos_y, *sin_y;        /* per mode, at the corners' y (rows of whole PSI_ROWS blocks): cos, sin(ky y) */
    int rows;                     /* those rows */
    SliceWork work;               /* the work arrays of a slice computed in the step */
    Slice held_slice[2];          /* slices k0, k0 + 1 */
    long k0;                      /* the slice held in held_slice[0] */
    bool held;
    double *low_x, *high_x, *low_y, *high_y; /* per row of x faces (ny) and of y faces (ny + 1): the least and
                                                the largest value in the two slices held */
    CurrentField faces;           /* nu_x, nu_y, sign_x, sign_y, moves_*, side_out of the interval */
    Ahead ahead;                  /* the next bracket's slice computed on a thread of its own */
} Turbulence;

static uint64_t splitmix64(uint64_t *state) {
    uint64_t z = (*state += 0x9E3779B97F4A7C15ULL);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
    return z ^ (z >> 31);
}

/* A uniform draw in [0, 1): the top 53 bits. */
static double uniform(uint64_t *state) { return (double)(splitmix64(state) >> 11) * 0x1.0p-53; }

/* The modes of the parameters (periodic box: each wavevector rounded to the box's nearest harmonic, a
 * direction drawn again while it rounds to zero or to a harmonic (or its opposite) already taken, so
 * that psi is periodic and the modes are distinct). False with a message when it cannot. */
static bool turbulence_modes(ModelInstance *m, Turbulence *tb) {
    int n = tb->n;
    double k_min = 2 * M_PI / m->r[R_turbulence_outer_scale], k_max = 2 * M_PI / m->r[R_turbulence_inner_scale];
    double span = log(k_max / k_min), rms = m->r[R_turbulence_rms], lambda = m->r[R_turbulence_unsteadiness];
    double lx = m->r[R_x_max] - m->r[R_x_min], ly = m->r[R_y_max] - m->r[R_y_min];
    bool periodic = m->i[I_boundary] == BOUNDARY_PERIODIC;
    uint64_t state = (uint64_t)m->i[I_turbulence_seed];
    double total = 0;
    for (int q = 0; q < n; q++) {
        double k = k_min * exp(span * (q + 0.5) / n);
        total += pow(k, -5.0 / 3.0) * k * span / n;
    }
    double scale = rms * rms / total; /* E(k) = scale k^-5/3 */
    for (int q = 0; q < n; q++) {
        double k = k_min * exp(span * (q + 0.5) / n), energy = scale * pow(k, -5.0 / 3.0) * k * span / n;
        double kx = 0, ky = 0;
        int tries = 0;
        for (;;) {
            double angle = 2 * M_PI * uniform(&state);
            kx = k * cos(angle), ky = k * sin(angle);
            if (!periodic) break;
            kx = 2 * M_PI * round(kx * lx / (2 * M_PI)) / lx;
            ky = 2 * M_PI * round(ky * ly / (2 * M_PI)) / ly;
            bool taken = kx == 0 && ky == 0;
            for (int r = 0; r < q && !taken; r++)
                taken = (tb->kx[r] == kx && tb->ky[r] == ky) || (tb->kx[r] == -kx && tb->ky[r] == -ky);
            if (!taken) break;
            if (++tries == 1000) {
                model_log(m, MODEL_ERROR, "parameter turbulence_modes = %d: the periodic box has too few distinct "
                          "harmonics between turbulence_outer_scale and turbulence_inner_scale; expected fewer modes "
                          "or a wider band", n);
                return false;
            }
        }
        double kq = hypot(kx, ky), amp = 2 * sqrt(energy) / kq;
        tb->kx[q] = kx, tb->ky[q] = ky, tb->amp[q] = amp;
        tb->phase[q] = 2 * M_PI * uniform(&state);
        double omega = lambda * sqrt(kq * kq * kq * scale * pow(kq, -5.0 / 3.0));
        tb->rate[q] = omega - kx * m->r[R_turbulence_drift_u] - ky * m->r[R_turbulence_drift_v];
    }
    return true;
}

/* The perturbation's (u, v) at (x, y) and time t, from the modes (the current at the vessel). */
static void turbulence_at(const Turbulence *tb, double x, double y, double t, double *u, double *v) {
    double su = 0, sv = 0;
    for (int q = 0; q < tb->n; q++) {
        double s = tb->amp[q] * sin(tb->kx[q] * x + tb->ky[q] * y + tb->phase[q] + tb->rate[q] * t);
        su -= tb->ky[q] * s; /* u = dpsi/dy, v = -dpsi/dx */
        sv += tb->kx[q] * s;
    }
    *u = su, *v = sv;
}

#define FACE_ROWS 16 /* rows of faces (and of cells) per block of a slice's faces */

/* The least and the largest of n values (selects, not fmin/fmax: the values are finite), in four lanes that
 * vectorise (the least of values is one value whatever the order). */
static inline __attribute__((always_inline)) void least_largest(const double *r, int n, double *low, double *high) {
    double lo[4] = {INFINITY, INFINITY, INFINITY, INFINITY}, hi[4] = {-INFINITY, -INFINITY, -INFINITY, -INFINITY};
    int q = 0;
    for (; q + 4 <= n; q += 4)
        for (int l = 0; l < 4; l++) {
            lo[l] = r[q + l] < lo[l] ? r[q + l] : lo[l];
            hi[l] = r[q + l] > hi[l] ? r[q + l] : hi[l];
        }
    for (; q < n; q++) {
        lo[0] = r[q] < lo[0] ? r[q] : lo[0];
        hi[0] = r[q] > hi[0] ? r[q] : hi[0];
    }
    double a = lo[0] < lo[1] ? lo[0] : lo[1], b = lo[2] < lo[3] ? lo[2] : lo[3];
    double c = hi[0] > hi[1] ? hi[0] : hi[1], d = hi[2] > hi[3] ? hi[2] : hi[3];
    *low = a < b ? a : b, *high = c > d ? c : d;
}

/* x / dx, or with `exact` (a constant where inlined) x (1 / dx), `inverse` = 1 / dx exact (dx a power of two):
 * the same value without a division. */
static inline __attribute__((always_inline)) double per_dx(double x, double dx, double inverse, bool exact) {
    return exact ? x * inverse : x / dx;
}

/* 1 / dx when it is exact (dx a power of two: x / dx is then x (1 / dx) to the bit), else 0. */
static double exact_inverse(double dx) {
    int exponent;
    return frexp(dx, &exponent) == 0.5 ? 1 / dx : 0;
}

/* Rows j0 <= j < j1 (<= ny + 1) of the faces' velocities from the corners' psi, u = (psi(i, j + 1) -
 * psi(i, j)) / dx at the x faces (rows j < ny) and v = -(psi(i + 1, j) - psi(i, j)) / dx at the y faces,
 * and each row's least and largest value into range (low_x, high_x: ny each; low_y, high_y: ny + 1). */
static inline __attribute__((always_inline)) void face_rows(const double *restrict psi, int nx, int ny, double dx,
                                                             double inverse, bool exact, double *restrict u,
                                                             double *restrict v, double *restrict range, int j0,
                                                             int j1) {
    size_t row = (size_t)nx + 1;
    double *low_x = range, *high_x = low_x + ny, *low_y = high_x + ny, *high_y = low_y + ny + 1;
    for (int j = j0; j < j1; j++) {
        const double *p0 = psi + (size_t)j * row, *p1 = p0 + row;
        double *ur = u + (size_t)j * row, *vr = v + (size_t)j * nx;
        if (j < ny) {
            for (int i = 0; i <= nx; i++) ur[i] = per_dx(p1[i] - p0[i], dx, inverse, exact);
            least_largest(ur, nx + 1, &low_x[j], &high_x[j]);
        }
        for (int i = 0; i < nx; i++) vr[i] = per_dx(-(p0[i + 1] - p0[i]), dx, inverse, exact);
        least_largest(vr, nx, &low_y[j], &high_y[j]);
    }
}

__attribute__((target_clones("avx2", "default")))
static void slice_face_rows(const double *restrict psi, int nx, int ny, double dx, double *restrict u,
                            double *restrict v, double *restrict range, int j0, int j1) {
    double inverse = exact_inverse(dx);
    if (inverse != 0) face_rows(psi, nx, ny, dx, inverse, true, u, v, range, j0, j1);
    else face_rows(psi, nx, ny, dx, 0, false, u, v, range, j0, j1);
}

/* Over the cells of rows j0 <= j < j1 the largest |divergence| (times dx), face speed and |du|, |dv| (selects,
 * not fmax: the values are finite) into out[0], [1], [2]; the last block also takes the top row of y faces. */
static inline __attribute__((always_inline)) void cell_rows(const double *restrict u, const double *restrict v,
                                                             int nx, int ny, double dx, double inverse, bool exact,
                                                             int j0, int j1, double *out) {
    size_t row = (size_t)nx + 1;
    double worst = 0, fastest = 0, steepest = 0;
    for (int j = j0; j < j1; j++) {
        const double *ur = u + (size_t)j * row, *v0 = v + (size_t)j * nx, *v1 = v0 + nx;
        for (int i = 0; i < nx; i++) {
            double du = ur[i + 1] - ur[i], dv = v1[i] - v0[i], div = fabs(per_dx(du + dv, dx, inverse, exact));
            double a = fabs(du) > fabs(dv) ? fabs(du) : fabs(dv), s = fabs(ur[i]) > fabs(v0[i]) ? fabs(ur[i]) : fabs(v0[i]);
            worst = div > worst ? div : worst;
            steepest = a > steepest ? a : steepest;
            fastest = s > fastest ? s : fastest;
        }
        fastest = fabs(ur[nx]) > fastest ? fabs(ur[nx]) : fastest;
    }
    if (j1 == ny)
        for (int i = 0; i < nx; i++) fastest = fabs(v[(size_t)ny * nx + i]) > fastest ? fabs(v[(size_t)ny * nx + i]) : fastest;
    out[0] = worst, out[1] = fastest, out[2] = steepest;
}

__attribute__((target_clones("avx2", "default")))
static void slice_cell_rows(const double *restrict u, const double *restrict v, int nx, int ny, double dx, int j0,
                            int j1, double *out) {
    double inverse = exact_inverse(dx);
    if (inverse != 0) cell_rows(u, v, nx, ny, dx, inverse, true, j0, j1, out);
    else cell_rows(u, v, nx, ny, dx, 0, false, j0, j1, out);
}

#define PSI_ROWS 4 /* corner rows of psi computed together (each mode's cos, sin(kx x) loaded once for them) */

/* PSI_ROWS corner rows of psi into out (nx + 1 each, rows apart): for each row r the sum over the modes, in
 * mode order, of cos(kx x_i) c[r][q] - sin(kx x_i) s[r][q], c = A cos(ky y + theta), s = A sin(...). Two modes
 * a pass (each row's values loaded and stored once for both, the additions in the same order). */
__attribute__((target_clones("avx2", "default")))
static void psi_rows(const Turbulence *tb, int nx, const double *c, const double *s, double *restrict out) {
    size_t row = (size_t)nx + 1;
    double *restrict o0 = out, *restrict o1 = out + row, *restrict o2 = out + 2 * row, *restrict o3 = out + 3 * row;
    for (int i = 0; i <= nx; i++) o0[i] = o1[i] = o2[i] = o3[i] = 0;
    int n = tb->n, q = 0;
    for (; q + 2 <= n; q += 2) {
        const double *restrict cx = tb->cos_x + (size_t)q * row, *restrict sx = tb->sin_x + (size_t)q * row;
        const double *restrict cx1 = cx + row, *restrict sx1 = sx + row;
        double a0 = c[q], a1 = c[n + q], a2 = c[2 * n + q], a3 = c[3 * n + q];
        double b0 = s[q], b1 = s[n + q], b2 = s[2 * n + q], b3 = s[3 * n + q];
        double d0 = c[q + 1], d1 = c[n + q + 1], d2 = c[2 * n + q + 1], d3 = c[3 * n + q + 1];
        double e0 = s[q + 1], e1 = s[n + q + 1], e2 = s[2 * n + q + 1], e3 = s[3 * n + q + 1];
        for (int i = 0; i <= nx; i++) {
            double x = cx[i], y = sx[i], x1 = cx1[i], y1 = sx1[i];
            o0[i] = (o0[i] + (x * a0 - y * b0)) + (x1 * d0 - y1 * e0);
            o1[i] = (o1[i] + (x * a1 - y * b1)) + (x1 * d1 - y1 * e1);
            o2[i] = (o2[i] + (x * a2 - y * b2)) + (x1 * d2 - y1 * e2);
            o3[i] = (o3[i] + (x * a3 - y * b3)) + (x1 * d3 - y1 * e3);
        }
    }
    for (; q < n; q++) { /* an odd count's last mode */
        const double *restrict cx = tb->cos_x + (size_t)q * row, *restrict sx = tb->sin_x + (size_t)q * row;
        double a0 = c[q], a1 = c[n + q], a2 = c[2 * n + q], a3 = c[3 * n + q];
        double b0 = s[q], b1 = s[n + q], b2 = s[2 * n + q], b3 = s[3 * n + q];
        for (int i = 0; i <= nx; i++) {
            double x = cx[i], y = sx[i];
            o0[i] += x * a0 - y * b0;
            o1[i] += x * a1 - y * b1;
            o2[i] += x * a2 - y * b2;
            o3[i] += x * a3 - y * b3;
        }
    }
}

/* Slice k (time k * update) of the perturbation into `out` with the work arrays w: psi at the corners, then
 * u = (psi(i, j + 1) - psi(i, j)) / dx, v = -(psi(i + 1, j) - psi(i, j)) / dx, each row's range of values and
 * the largest |divergence|, speed and strain. `threaded`: the blocks of rows are shared among the threads
 * (large grids); each value is the same operations whatever thread computes it (psi has rows for whole
 * blocks: the rows beyond ny are computed and not used), and a largest value is one whatever the order. */
static void turbulence_slice(const Plume *p, const Turbulence *tb, const SliceWork *w, bool threaded, long k,
                             Slice *out) {
    int nx = p->nx, ny = p->ny, n = tb->n, blocks = (ny + 1 + PSI_ROWS - 1) / PSI_ROWS;
    int face_blocks = (ny + 1 + FACE_ROWS - 1) / FACE_ROWS, cell_blocks = (ny + FACE_ROWS - 1) / FACE_ROWS;
    double t = (double)k * tb->update, dx = p->dx, *time_c = w->time_c, *time_s = w->time_c + n;
    double *u = out->u, *v = out->v, *range = out->range;
    for (int q = 0; q < n; q++) { /* the modes' phases at t: theta = phase + rate t */
        double theta = tb->phase[q] + tb->rate[q] * t;
        time_c[q] = cos(theta), time_s[q] = sin(theta);
    }
#pragma omp parallel num_threads(p->threads) if (threaded)
    {
#ifdef _OPENMP
        int thread = omp_get_thread_num();
#else
        int thread = 0;
#endif
        double *c = w->row_c + (size_t)thread * 2 * PSI_ROWS * n, *s = c + PSI_ROWS * n;
#pragma omp for schedule(static)
        for (int b = 0; b < blocks; b++) {
            for (int r = 0; r < PSI_ROWS; r++) {
                size_t row = (size_t)b * PSI_ROWS + r;
                for (int q = 0; q < n; q++) { /* A cos(ky y + theta), A sin(ky y + theta) */
                    double cy = tb->cos_y[(size_t)q * tb->rows + row], sy = tb->sin_y[(size_t)q * tb->rows + row];
                    c[r * n + q] = tb->amp[q] * (cy * time_c[q] - sy * time_s[q]);
                    s[r * n + q] = tb->amp[q] * (sy * time_c[q] + cy * time_s[q]);
                }
            }
            psi_rows(tb, nx, c, s, w->psi + (size_t)b * PSI_ROWS * (nx + 1));
        }
#pragma omp for schedule(static)
        for (int b = 0; b < face_blocks; b++) {
            int j1 = (b + 1) * FACE_ROWS < ny + 1 ? (b + 1) * FACE_ROWS : ny + 1;
            slice_face_rows(w->psi, nx, ny, dx, u, v, range, b * FACE_ROWS, j1);
        }
#pragma omp for schedule(static)
        for (int b = 0; b < cell_blocks; b++) {
            int j1 = (b + 1) * FACE_ROWS < ny ? (b + 1) * FACE_ROWS : ny;
            slice_cell_rows(u, v, nx, ny, dx, b * FACE_ROWS, j1, w->block_max + 3 * (size_t)b);
        }
    }
    double worst = 0, fastest = 0, steepest = 0;
    for (int b = 0; b < cell_blocks; b++) {
        const double *m = w->block_max + 3 * (size_t)b;
        worst = m[0] > worst ? m[0] : worst;
        fastest = m[1] > fastest ? m[1] : fastest;
        steepest = m[2] > steepest ? m[2] : steepest;
    }
    out->divergence = worst, out->speed = fastest, out->strain = steepest / dx;
}

#define AHEAD_MODE_CORNERS 1000000 /* slices from modes x corners this many are computed ahead (below, a
                                      slice is too short for a thread to pay) */

/* The thread of the slices computed ahead: sleeps until a slice is asked for, computes it, says so. */
static void *ahead_thread(void *arg) {
    Turbulence *tb = arg;
    Ahead *a = &tb->ahead;
    pthread_mutex_lock(&a->lock);
    for (;;) {
        while (!a->busy && !a->quit) pthread_cond_wait(&a->wake, &a->lock);
        if (a->quit) break;
        long k = a->k;
        pthread_mutex_unlock(&a->lock);
        turbulence_slice(a->p, tb, &a->work, false, k, &a->slice);
        pthread_mutex_lock(&a->lock);
        a->busy = false;
        pthread_cond_broadcast(&a->done);
    }
    pthread_mutex_unlock(&a->lock);
    return NULL;
}

/* Ask the thread for slice k (when it is idle and has not got it). */
static void slice_ahead(Turbulence *tb, long k) {
    Ahead *a = &tb->ahead;
    if (!a->running || a->pid != getpid()) return;
    pthread_mutex_lock(&a->lock);
    if (!a->busy && a->k != k) {
        a->k = k, a->busy = true;
        pthread_cond_signal(&a->wake);
    }
    pthread_mutex_unlock(&a->lock);
}

/* Slice k into held_slice[slot]: the thread's (waiting for it while under way; its arrays and the slot's
 * exchanged), else computed here. */
static void slice_take(Plume *p, Turbulence *tb, long k, int slot) {
    Ahead *a = &tb->ahead;
    Slice *out = &tb->held_slice[slot];
    if (a->running && a->pid == getpid()) {
        pthread_mutex_lock(&a->lock);
        if (a->k == k) {
            while (a->busy) pthread_cond_wait(&a->done, &a->lock);
            Slice t = *out;
            *out = a->slice, a->slice = t;
            a->k = LONG_MIN;
            pthread_mutex_unlock(&a->lock);
            return;
        }
        pthread_mutex_unlock(&a->lock);
    }
    turbulence_slice(p, tb, &tb->work, p->threads > 1 && (double)p->nx * p->ny >= THREADED_CELLS, k, out);
}

/* The sign of each of `lines` rows of n Courant numbers: 1 all >= 0, -1 all < 0, 0 mixed. */
static void nu_signs(signed char *sign, const double *nu, int lines, int n) {
    for (int l = 0; l < lines; l++) {
        const double *r = nu + (size_t)l * n;
        int forward = 0;
        for (int q = 0; q < n; q++) forward += r[q] >= 0;
        sign[l] = forward == n ? 1 : (forward == 0 ? -1 : 0);
    }
}

/* The interval's Courant numbers (mean current + perturbation) of n faces: mean + (s0 + a (s1 - s0)) dt / dx,
 * `mean` a current_file's Courant numbers. */
__attribute__((target_clones("avx2", "default")))
static void blend_turbulence(double *restrict nu, const double *restrict mean, const double *restrict s0,
                             const double *restrict s1, size_t n, double a, double dt, double dx) {
    for (size_t q = 0; q < n; q++) nu[q] = mean[q] + (s0[q] + a * (s1[q] - s0[q])) * dt / dx;
}

/* The least and largest value of each of `lines` rows over two slices, from each slice's: r0, r1 hold a
 * slice's least values of the rows (lines) and then its largest. */
static void row_ranges(double *low, double *high, const double *r0, const double *r1, int lines) {
    for (int l = 0; l < lines; l++) {
        low[l] = r0[l] < r1[l] ? r0[l] : r1[l];
        high[l] = r0[lines + l] > r1[lines + l] ? r0[lines + l] : r1[lines + l];
    }
}

/* The sign of each row of a uniform velocity w plus a perturbation within [low, high]: a blend s0 + a (s1 -
 * s0) lies between s0 and s1 in floating point too (line_signs), and adding w and scaling by dt / dx are
 * monotonic roundings, so w + low >= 0 (w + high < 0) gives every face of the row that sign. */
static void range_signs(signed char *sign, const double *low, const double *high, double w, int lines) {
    for (int l = 0; l < lines; l++) sign[l] = w + low[l] >= 0 ? 1 : (w + high[l] < 0 ? -1 : 0);
}

/* Hold the slices k and k + 1 (the bracket [k update, (k + 1) update]): computed, or the next bracket's first
 * slice the last one's second. */
static void turbulence_hold(ModelInstance *m, Plume *p, long k) {
    Turbulence *tb = p->turb;
    if (tb->held && k == tb->k0) return;
    int ny = p->ny;
    Slice *held = tb->held_slice;
    if (tb->held && k == tb->k0 + 1) {
        Slice t = held[0];
        held[0] = held[1], held[1] = t;
    } else {
        slice_take(p, tb, k, 0);
    }
    slice_take(p, tb, k + 1, 1);
    slice_ahead(tb, k + 2);
    tb->k0 = k, tb->held = true;
    m->r[R_turbulence_divergence] = held[1].divergence;
    row_ranges(tb->low_x, tb->high_x, held[0].range, held[1].range, ny);
    row_ranges(tb->low_y, tb->high_y, held[0].range + 2 * ny, held[1].range + 2 * ny, ny + 1);
}

/* The bracket of an advance starting at t: the k with k update <= t < (k + 1) update (a t within 1e-9 of
 * a bracket's end belongs to the next one, so that no piece is empty). */
static long turbulence_bracket(const Turbulence *tb, double t) {
    long k = (long)floor(t / tb->update);
    if ((double)(k + 1) * tb->update - t <= 1e-9 * tb->update) k++;
    return k;
}

/* The faces of the interval of length dt around t with the perturbation added to the current. With the
 * uniform current the sweeps make each face's Courant number from the slices (faces.blend) and only the
 * end faces' (the ghosts, the sides' outflow) are stored; with current_file all are stored. */
static CurrentField *turbulence_faces(ModelInstance *m, Plume *p, double t, double dt) {
    Turbulence *tb = p->turb;
    CurrentField *f = &tb->faces;
    int nx = p->nx, ny = p->ny;
    size_t count_x = (size_t)(nx + 1) * ny, count_y = (size_t)nx * (ny + 1);
    long k = (long)floor(t / tb->update);
    turbulence_hold(m, p, k);
    double a = t / tb->update - (double)k, dx = p->dx;
    f->moves_x = f->moves_y = true;
    if (p->field) {
        field_faces(p, t, dt);
        const Slice *s0 = &tb->held_slice[0], *s1 = &tb->held_slice[1];
        blend_turbulence(f->nu_x, p->field->nu_x, s0->u, s1->u, count_x, a, dt, dx);
        blend_turbulence(f->nu_y, p->field->nu_y, s0->v, s1->v, count_y, a, dt, dx);
        nu_signs(f->sign_x, f->nu_x, ny, nx + 1);
        nu_signs(f->sign_y, f->nu_y, ny + 1, nx);
        f->blend[0][0] = f->blend[0][1] = f->blend[1][0] = f->blend[1][1] = NULL;
    } else {
        double u, v;
        current_at(m, t, &u, &v);
        const double *u0 = tb->held_slice[0].u, *u1 = tb->held_slice[1].u;
        const double *v0 = tb->held_slice[0].v, *v1 = tb->held_slice[1].v;
        f->blend[0][0] = u0, f->blend[0][1] = u1, f->blend[1][0] = v0, f->blend[1][1] = v1;
        f->blend_w[0] = u, f->blend_w[1] = v, f->blend_a = a, f->blend_dt = dt, f->blend_dx = dx;
        f->blend_inverse = exact_inverse(dx);
        range_signs(f->sign_x, tb->low_x, tb->high_x, u, ny);
        range_signs(f->sign_y, tb->low_y, tb->high_y, v, ny + 1);
        for (int j = 0; j < ny; j++) /* the end faces of the rows, for the ghosts and the outflow */
            for (int e = 0; e < 2; e++) {
                size_t q = (size_t)j * (nx + 1) + (size_t)(e ? nx : 0);
                f->nu_x[q] = (u + (u0[q] + a * (u1[q] - u0[q]))) * dt / dx;
            }
        for (int e = 0; e < 2; e++)
            for (int i = 0; i < nx; i++) {
                size_t q = (size_t)(e ? ny : 0) * nx + (size_t)i;
                f->nu_y[q] = (v + (v0[q] + a * (v1[q] - v0[q]))) * dt / dx;
            }
    }
    double out[4] = {0, 0, 0, 0};
    for (int j = 0; j < ny; j++) out[0] -= f->nu_x[(size_t)j * (nx + 1)], out[1] += f->nu_x[(size_t)j * (nx + 1) + nx];
    for (int i = 0; i < nx; i++) out[2] -= f->nu_y[i], out[3] += f->nu_y[(size_t)ny * nx + i];
    memcpy(f->side_out, out, sizeof out);
    return f;
}

/* --------------------------------------------------------------------------- diffusion ---- */

/* One explicit 5-point sub-step with diffusion number r into p->w; returns the mass that left. */
__attribute__((target_clones("avx2", "default")))
static double diffuse(Plume *p, double r, int boundary) {
    const ptrdiff_t s = p->stride;
    for (int j = 0; j < p->ny; j++) {
        const double *c = p->c + AT(p, 0, j);
        double *w = p->w + AT(p, 0, j);
        for (int i = 0; i < p->nx; i++)
            w[i] = c[i] + r * (c[i - 1] + c[i + 1] + c[i - s] + c[i + s] - 4 * c[i]);
    }
    if (boundary != BOUNDARY_OPEN) return 0;
    double out = 0;
    for (int j = 0; j < p->ny; j++) {
        const double *c = p->c + AT(p, 0, j);
        out += (c[0] - c[-1]) + (c[p->nx - 1] - c[p->nx]);
    }
    for (int i = 0; i < p->nx; i++) {
        const double *c0 = p->c + AT(p, i, 0), *c1 = p->c + AT(p, i, p->ny - 1);
        out += (c0[0] - c0[-s]) + (c1[0] - c1[s]);
    }
    return r * out * p->dx * p->dx;
}

/* diffuse() with land (land_file): the 5-point flux form, each face's flux r (c_n - c) times its openness, so
 * no flux crosses a face with land on a side (an edge face by its ghost, as without land); land cells keep
 * 0. Every interior flux is added to one cell and taken from the other: mass conserved to round-off. */
__attribute__((target_clones("avx2", "default")))
static double diffuse_land(Plume *p, double r, int boundary) {
    const ptrdiff_t s = p->stride;
    const int nx = p->nx;
    for (int j = 0; j < p->ny; j++) {
        const double *c = p->c + AT(p, 0, j);
        double *w = p->w + AT(p, 0, j);
        const double *ox = p->open_x + (size_t)j * (nx + 1), *south = p->open_y + (size_t)j * nx, *north = south + nx;
        for (int i = 0; i < nx; i++)
            w[i] = c[i] + r * (ox[i] * (c[i - 1] - c[i]) + ox[i + 1] * (c[i + 1] - c[i]) + south[i] * (c[i - s] - c[i])
                               + north[i] * (c[i + s] - c[i]));
    }
    if (boundary != BOUNDARY_OPEN) return 0;
    double out = 0; /* a land cell on the edge holds 0, as its ghost does */
    for (int j = 0; j < p->ny; j++) {
        const double *c = p->c + AT(p, 0, j);
        out += (c[0] - c[-1]) + (c[nx - 1] - c[nx]);
    }
    for (int i = 0; i < nx; i++) {
        const double *c0 = p->c + AT(p, i, 0), *c1 = p->c + AT(p, i, p->ny - 1);
        out += (c0[0] - c0[-s]) + (c1[0] - c1[s]);
    }
    return r * out * p->dx * p->dx;
}

/* Prop-wash: the extra term div(k_v grad c), k_v = k_e exp(-d^2/R^2), advanced on its own, on the window of
 * cells within 3 radii of the vessel only (k_v <= 1.2e-4 k_e beyond), with zero flux across the window's
 * edge. Explicit flux form with its own sub-steps, k_e dt_v / dx^2 <= DIFFUSION_NUMBER: every face flux
 * is added to one cell and taken from its neighbour (mass conserved to round-off) and each cell's new
 * value is a convex combination of old ones (positive). */

static int clamp_index(double index, int n) { return index < 0 ? 0 : (index > n - 1 ? n - 1 : (int)index); }

/* Set the window and its face coefficients k_v dt_v / dx^2 for advancing the term over dt (the vessel's
 * inputs are constant over a macro step); returns false if the term is zero or the window is empty. */
static bool prepare_mixing(Plume *p, const ModelInstance *m, double dt) {
    double k_e = m->r[R_vessel_mixing_k] * fabs(m->r[R_usv_thrust]) / m->r[R_vessel_mixing_thrust];
    double radius = m->r[R_vessel_mixing_radius], xu = m->r[R_usv_x], yu = m->r[R_usv_y], dx = p->dx;
    if (!(k_e > 0)) return false;
    double reach = 3 * radius;
    int i0 = clamp_index(floor((xu - reach - p->xc0) / dx), p->nx);
    int i1 = clamp_index(ceil((xu + reach - p->xc0) / dx), p->nx);
    int j0 = clamp_index(floor((yu - reach - p->yc0) / dx), p->ny);
    int j1 = clamp_index(ceil((yu + reach - p->yc0) / dx), p->ny);
    int nw = i1 - i0 + 1, mw = j1 - j0 + 1;
    if (nw < 2 && mw < 2) return false; /* one cell (the vessel is off the grid): no face inside */
    p->mix_i0 = i0;
    p->mix_j0 = j0;
    p->mix_nw = nw;
    p->mix_mw = mw;
    p->mix_n = (int)ceil(dt * k_e / (DIFFUSION_NUMBER * dx * dx));
    double scale = k_e * (dt / p->mix_n) / (dx * dx), inv_r2 = 1 / (radius * radius);
    for (int j = 0; j < mw; j++) { /* 0 on the window's edge */
        double y = p->yc0 + (j0 + j) * dx - yu, yn = y + 0.5 * dx;
        for (int i = 0; i < nw; i++) {
            double x = p->xc0 + (i0 + i) * dx - xu, xe = x + 0.5 * dx;
            p->mix_east[j * nw + i] = i < nw - 1 ? scale * exp(-(xe * xe + y * y) * inv_r2) : 0;
            p->mix_north[j * nw + i] = j < mw - 1 ? scale * exp(-(x * x + yn * yn) * inv_r2) : 0;
            if (p->land) { /* no prop-wash flux into land */
                if (i < nw - 1) p->mix_east[j * nw + i] *= p->open_x[(size_t)(j0 + j) * (p->nx + 1) + i0 + i + 1];
                if (j < mw - 1) p->mix_north[j * nw + i] *= p->open_y[(size_t)(j0 + j + 1) * p->nx + i0 + i];
            }
        }
    }
    return true;
}

/* Advance the term over the dt given to prepare_mixing, in place on the window. */
static void vessel_mixing(Plume *p) {
    int nw = p->mix_nw, mw = p->mix_mw;
    const double *east = p->mix_east, *north = p->mix_north;
    double *old = p->mix_old;
    for (int sub = 0; sub < p->mix_n; sub++) {
        for (int j = 0; j < mw; j++)
            memcpy(old + j * nw, p->c + AT(p, p->mix_i0, p->mix_j0 + j), sizeof(double) * (size_t)nw);
        for (int j = 0; j < mw; j++) {
            double *c = p->c + AT(p, p->mix_i0, p->mix_j0 + j);
            const double *o = old + j * nw;
            for (int i = 0; i < nw - 1; i++) {
                double f = east[j * nw + i] * (o[i + 1] - o[i]);
                c[i] += f;
                c[i + 1] -= f;
            }
            if (j == mw - 1) continue;
            double *cn = c + p->stride;
            for (int i = 0; i < nw; i++) {
                double f = north[j * nw + i] * (o[i + nw] - o[i]);
                c[i] += f;
                cn[i] -= f;
            }
        }
    }
}

/* ------------------------------------------------------------------------ wash jets ---- */

/* The propellers' jets (wash; readme.md, "The propellers' wash"). Thrust T of a propeller of diameter D_p
 * leaves it as a round jet of efflux velocity V0 = 1.59 sqrt(|T| / (rho D_p^2)) (Hamill; Blaauw & van de
 * Kaa) and diameter D0 = 0.71 D_p (Berger et al.). Beyond the zone of flow establishment, s >= s0 = 6.2 D0,
 * the centreline excess velocity is u_m = V0 s0 / s and the profile Gaussian of sigma = 0.081 s (Albertson,
 * Dai, Jensen & Rouse 1950), so the jet's volume flux Q = 2 pi sigma^2 u_m grows at dQ/ds = 2 pi 0.081^2
 * 6.2 V0 D0 (entrainment). Each thruster emits a parcel of its jet every wash_emit_period (dt_e) at
 * s = s0 behind it; the parcel moves with the water plus u_m along the jet, ds/dt = u_m (so s^2 grows by
 * 2 V0 s0 dt exactly), and ends where u_m falls to wash_end_speed. Over a move of ds the clean share beta
 * of the water it entrains, beta dQ/ds ds dt_e, is spread over the dye layer of depth h with the
 * parcel's Gaussian footprint G (normalised on the cells): c *= exp(-W ds G), W = beta (dQ/ds) dt_e / h.
 * The dye taken is counted in mass_mixed_down (mixed beneath the layer). */

#define WASH_EFFLUX_VELOCITY 1.59 /* V0 = 1.59 n D_p sqrt(K_T) = 1.59 sqrt(T / (rho D_p^2)) */
#define WASH_EFFLUX_DIAMETER 0.71 /* D0 / D_p */
#define WASH_ESTABLISHED 6.2      /* s0 / D0, and u_m s = 6.2 V0 D0 beyond it */
#define WASH_SPREAD 0.081         /* sigma / s */
#define WASH_REACH 3.0            /* a footprint covers +- 3 sigma */
#define WASH_MAX_SIGMA 8.0        /* m: a wider parcel (an end speed far below the jet's) is cut here */
#define WASH_BATCH 0.5            /* a parcel dilutes once it has moved this share of its sigma */
#define WASH_PIECES 64            /* a move is laid in this many pieces at most */
#define RHO_WATER 1025.0          /* kg/m^3 */

typedef struct WashParcel {
    double x, y;   /* centre (m) */
    double ex, ey; /* the jet's direction (unit) */
    double s;      /* distance from the jet's origin (m) */
    double k;      /* u_m s = V0 s0 (m^2/s) */
    double weight; /* W = beta (dQ/ds) dt_e / h (m) */
    double s_mixed, x_mixed, y_mixed; /* s and the centre at its last dilution */
} WashParcel;

static int wash_reach_cells(double dx) { return (int)ceil(WASH_REACH * WASH_MAX_SIGMA / dx) + 1; }

/* Emit each thruster's parcel of a period of dt_e (the thrusts and pose of this step). */
static void wash_emit(ModelInstance *m, Plume *p, double dt_e) {
    double psi = m->r[R_usv_psi], cp = cos(psi), sp = sin(psi);
    double d0 = WASH_EFFLUX_DIAMETER * m->r[R_wash_propeller_diameter], s0 = WASH_ESTABLISHED * d0;
    double entrain = 2 * M_PI * WASH_SPREAD * WASH_SPREAD * WASH_ESTABLISHED; /* dQ/ds / (V0 D0) */
    double thrusts[2] = {m->r[R_usv_thrust_port], m->r[R_usv_thrust_stbd]};
    double side[2] = {m->r[R_wash_thruster_y], -m->r[R_wash_thruster_y]}, bx = m->r[R_wash_thruster_x];
    for (int n = 0; n < 2; n++) {
        double thrust = thrusts[n];
        if (!(fabs(thrust) > 0)) continue;
        double v0 = WASH_EFFLUX_VELOCITY * sqrt(fabs(thrust) / RHO_WATER) / m->r[R_wash_propeller_diameter];
        if (!(v0 > m->r[R_wash_end_speed])) continue; /* the jet ends before it is established */
        int capacity = m->i[I_wash_parcels];
        if (p->parcel_count == capacity) { /* full: the oldest goes */
            p->parcel_head = (p->parcel_head + 1) % capacity;
            p->parcel_count--;
        }
        WashParcel *q = &p->parcels[(p->parcel_head + p->parcel_count) % capacity];
        p->parcel_count++;
        double sign = thrust > 0 ? -1 : 1; /* ahead thrust: the jet goes astern */
        q->ex = sign * cp, q->ey = sign * sp;
        q->x = m->r[R_usv_x] + cp * bx - sp * side[n] + q->ex * s0;
        q->y = m->r[R_usv_y] + sp * bx + cp * side[n] + q->ey * s0;
        q->s = q->s_mixed = s0;
        q->x_mixed = q->x, q->y_mixed = q->y;
        q->k = v0 * s0;
        q->weight = m->r[R_wash_clean_share] * entrain * v0 * d0 * dt_e / m->r[R_wash_layer_depth];
    }
}

/* Dilute the field under a parcel that moved ds since its last dilution, centred at (x, y) with sigma;
 * the footprint's weights are separable, exp(-x^2/2sigma^2) exp(-y^2/2sigma^2). Returns the mass taken. */
static double wash_dilute(Plume *p, double weight, double ds, double x, double y, double sigma, int box[4]) {
    double dx = p->dx, inv = 1 / (2 * sigma * sigma), removed = 0;
    int reach = (int)ceil(WASH_REACH * (sigma > dx ? sigma : dx) / dx);
    if (reach > p->wash_reach) reach = p->wash_reach;
    int ic = (int)floor((x - p->xc0) / dx + 0.5), jc = (int)floor((y - p->yc0) / dx + 0.5), width = 2 * reach + 1;
    double *gx = p->wash_weight, *gy = p->wash_weight + width, sum_x = 0, sum_y = 0;
    for (int n = 0; n < width; n++) { /* the whole footprint, on the grid or not: its normalisation */
        double a = p->xc0 + (ic - reach + n) * dx - x, b = p->yc0 + (jc - reach + n) * dx - y;
        gx[n] = exp(-a * a * inv), gy[n] = exp(-b * b * inv);
        sum_x += gx[n], sum_y += gy[n];
    }
    double scale = weight * ds / (sum_x * sum_y * dx * dx); /* W ds G, G summing to 1 over the cells */
    int a0 = ic - reach < 0 ? 0 : ic - reach, b0 = jc - reach < 0 ? 0 : jc - reach;
    int a1 = ic + reach > p->nx - 1 ? p->nx - 1 : ic + reach, b1 = jc + reach > p->ny - 1 ? p->ny - 1 : jc + reach;
    for (int j = b0; j <= b1; j++) {
        double row = scale * gy[j - jc + reach], *c = &p->c[AT(p, 0, j)];
        for (int i = a0; i <= a1; i++) {
            double share = exp(-row * gx[i - ic + reach]);
            removed += c[i] * (1 - share);
            c[i] *= share;
        }
    }
    if (a0 <= a1 && b0 <= b1) {
        box[0] = a0 < box[0] ? a0 : box[0], box[1] = b0 < box[1] ? b0 : box[1];
        box[2] = a1 > box[2] ? a1 : box[2], box[3] = b1 > box[3] ? b1 : box[3];
    }
    return removed;
}

/* Move the parcels over [t, t + dt]; a parcel dilutes the field once it has moved WASH_BATCH of its
 * sigma since its last dilution (or ends), the move's dilution laid at the move's middle. The cells
 * touched widen box. */
static void wash_advance(ModelInstance *m, Plume *p, double t, double dt, int box[4]) {
    int capacity = m->i[I_wash_parcels], alive = 0;
    double end = m->r[R_wash_end_speed], removed = 0;
    WashParcel *kept = p->parcels;
    for (int q = 0; q < p->parcel_count; q++) {
        WashParcel parcel = kept[(p->parcel_head + q) % capacity];
        double s_end = parcel.k / end, s1 = sqrt(parcel.s * parcel.s + 2 * parcel.k * dt), u, v;
        if (s1 > s_end) s1 = s_end;
        current_at_point(m, p->field, parcel.x, parcel.y, t + 0.5 * dt, &u, &v);
        parcel.x += u * dt + parcel.ex * (s1 - parcel.s);
        parcel.y += v * dt + parcel.ey * (s1 - parcel.s);
        parcel.s = s1;
        double ds = s1 - parcel.s_mixed, sigma = WASH_SPREAD * 0.5 * (parcel.s_mixed + s1);
        sigma = sigma < p->dx ? p->dx : (sigma > WASH_MAX_SIGMA ? WASH_MAX_SIGMA : sigma); /* the grid's */
        if (ds > 0 && (ds >= WASH_BATCH * sigma || s1 >= s_end)) {
            /* the move laid along its path in pieces of at most WASH_BATCH sigma, each at its middle */
            double moved_x = parcel.x - parcel.x_mixed, moved_y = parcel.y - parcel.y_mixed;
            int pieces = (int)ceil(hypot(moved_x, moved_y) / (WASH_BATCH * sigma));
            pieces = pieces < 1 ? 1 : (pieces > WASH_PIECES ? WASH_PIECES : pieces);
            for (int n = 0; n < pieces; n++) {
                double f = (n + 0.5) / pieces;
                removed += wash_dilute(p, parcel.weight, ds / pieces, parcel.x_mixed + f * moved_x,
                                       parcel.y_mixed + f * moved_y, sigma, box);
            }
            parcel.s_mixed = s1, parcel.x_mixed = parcel.x, parcel.y_mixed = parcel.y;
        }
        if (s1 < s_end) kept[(p->parcel_head + alive++) % capacity] = parcel;
    }
    p->parcel_count = alive;
    m->r[R_mass_mixed_down] += removed * p->dx * p->dx;
}

/* The wash over the step [t, t + h]: every wash_emit_period the parcels move and dilute over the time
 * since the last time, then each thruster emits its next; true if the field changed (box: its cells). */
static bool wash_step(ModelInstance *m, Plume *p, double t, double h, int box[4]) {
    p->wash_clock += h;
    if (p->wash_clock + 1e-9 * h < m->r[R_wash_emit_period]) return false;
    double dt = p->wash_clock;
    p->wash_clock = 0;
    box[0] = p->nx, box[1] = p->ny, box[2] = -1, box[3] = -1;
    wash_advance(m, p, t + h - dt, dt, box);
    wash_emit(m, p, dt);
    return box[2] >= 0;
}

/* --------------------------------------------------------------------------- sources ---- */

/* A deposit: the values added to cells (i, j), (i + 1, j), (i, j + 1), (i + 1, j + 1). */
typedef struct {
    int i, j;
    double amount[4];
} Deposit;

/* Area weighting of mass over the four nearest cell centres; false if the point is not between the
 * first and last cell centres. */
static bool locate(const Plume *p, double x, double y, double mass, Deposit *d) {
    double fx = (x - p->xc0) / p->dx, fy = (y - p->yc0) / p->dx;
    if (!(fx >= 0 && fx <= p->nx - 1 && fy >= 0 && fy <= p->ny - 1)) return false;
    int i = (int)fx, j = (int)fy;
    if (i > p->nx - 2) i = p->nx - 2;
    if (j > p->ny - 2) j = p->ny - 2;
    double wx = fx - i, wy = fy - j, amount = mass / (p->dx * p->dx);
    d->i = i;
    d->j = j;
    d->amount[0] = amount * (1 - wx) * (1 - wy);
    d->amount[1] = amount * wx * (1 - wy);
    d->amount[2] = amount * (1 - wx) * wy;
    d->amount[3] = amount * wx * wy;
    return true;
}

/* The source's deposit over a sub-step of dt at t_mid into d (mass counted in tally); false if none. */
static bool release(ModelInstance *m, Plume *p, double t_mid, double dt, bool spinup, Tally *tally, Deposit *d) {
    double q = m->r[R_release_rate];
    if (!(q > 0)) return false;
    double x = m->r[R_source_x], y = m->r[R_source_y];
    if (!spinup) {
        if (t_mid < m->r[R_source_on_time] || t_mid >= m->r[R_source_off_time]) return false;
        x += m->r[R_source_drift_u] * (t_mid - m->start_time);
        y += m->r[R_source_drift_v] * (t_mid - m->start_time);
    }
    if (p->land && locate(p, x, y, q * dt, d)
        && (LAND(p, d->i, d->j) || LAND(p, d->i + 1, d->j) || LAND(p, d->i, d->j + 1) || LAND(p, d->i + 1, d->j + 1))) {
        if (!p->warned_source_land) {
            p->warned_source_land = true;
            model_log(m, MODEL_WARNING, "source at (%g, %g) m reached land (land_file) at t = %g s; it releases "
                      "nothing while a cell it would fill is land", x, y, t_mid);
        }
        return false;
    }
    if (locate(p, x, y, q * dt, d)) {
        tally->mass_released += q * dt;
        return true;
    }
    if (!p->warned_source) {
        p->warned_source = true;
        model_log(m, MODEL_WARNING, "source at (%g, %g) m left the grid at t = %g s; it releases nothing "
                  "while outside", x, y, t_mid);
    }
    return false;
}

/* Add a deposit into the padded array f. */
static void deposit(const Plume *p, double *f, const Deposit *d) {
    size_t k = AT(p, d->i, d->j), s = (size_t)p->stride;
    f[k] += d->amount[0];
    f[k + 1] += d->amount[1];
    f[k + s] += d->amount[2];
    f[k + s + 1] += d->amount[3];
}

/* ------------------------------------------------------------ implicit diffusion (ADI) ---- */

/* Scheme adi: the uniform diffusion over an advection interval by Peaceman-Rachford steps,
 *   (I - a Dx) c* = (I + a Dy) c + f dt/2,   (I - a Dy) c' = (I + a Dx) c* + f dt/2,   a = k dt / (2 dx^2),
 * f the source's deposit per unit time (so the source adds dt (I - a Dy)^-1 (I - a Dx)^-1 f, >= 0 at any
 * a). Second order in time and space, unconditionally stable; positive when a <= 1/2 (every explicit
 * half is then a convex combination and every implicit one an M-matrix inverse). Above that a step is
 * kept only if the whole field is >= 0 after it, else the interval is redone in 2, 4, ... steps, down to
 * a <= 1/2 if need be. The line solves are independent: rows (blocks of BLOCK_ROWS) or chunks of
 * columns shared among the threads; each value is computed by the same operations whatever thread
 * computes it, and the sums are taken serially (the same bits for any thread count). */

#define BLOCK_ROWS 8       /* rows solved together along x (independent recurrences in flight) */
#define BLOCK_COLUMNS 256  /* most columns per chunk of the solves along y */
#define CHUNK_BYTES 262144 /* a chunk of columns: about this much, so that it stays in cache between sweeps */

/* The line system -a x[i-1] + (1 + 2a) x[i] - a x[i+1] = d[i], i < n, factored (Thomas); an end with a
 * zero-flux ghost (copy, mirror) has 1 + a on the diagonal, one with a clean ghost (0) 1 + 2a; periodic
 * is cyclic, solved by Sherman-Morrison with the vector cyc. */
typedef struct {
    int n;
    double a, *inv, *gain, *cyc, cyc_low, cyc_high;
    bool periodic;
    int mode_low, mode_high;
} Line;

static void line_setup(Line *l, int n, double a, int mode_low, int mode_high, double *memory) {
    l->n = n;
    l->a = a;
    l->inv = memory;
    l->gain = memory + n;
    l->cyc = memory + 2 * n;
    l->mode_low = mode_low;
    l->mode_high = mode_high;
    l->periodic = mode_low == GHOST_WRAP;
    double diag = 1 + 2 * a;
    double low = l->periodic ? 2 * diag : (mode_low == GHOST_ZERO ? diag : 1 + a);
    double high = l->periodic ? diag + a * a / diag : (mode_high == GHOST_ZERO ? diag : 1 + a);
    double beta = low;
    for (int i = 0; i < n; i++) {
        if (i > 0) beta = (i == n - 1 ? high : diag) - a * l->gain[i - 1];
        l->inv[i] = 1 / beta;
        l->gain[i] = a / beta;
    }
    if (!l->periodic) return;
    double *z = l->cyc; /* B z = u, u = (-diag, 0, ..., 0, -a) */
    for (int i = 0; i < n; i++) z[i] = ((i == 0 ? -diag : 0) + (i == n - 1 ? -a : 0) + (i ? a * z[i - 1] : 0)) * l->inv[i];
    for (int i = n - 2; i >= 0; i--) z[i] += l->gain[i] * z[i + 1];
    double ratio = a / diag, denominator = 1 + z[0] + ratio * z[n - 1];
    l->cyc_low = 1 / denominator;
    l->cyc_high = ratio / denominator;
}

/* Solve in place on the line x[0], x[s], ..., x[(n - 1) s]. */
static void line_solve(const Line *l, double *x, ptrdiff_t s) {
    int n = l->n;
    x[0] *= l->inv[0];
    for (int i = 1; i < n; i++) x[i * s] = (x[i * s] + l->a * x[(i - 1) * s]) * l->inv[i];
    for (int i = n - 2; i >= 0; i--) x[i * s] += l->gain[i] * x[(i + 1) * s];
    if (!l->periodic) return;
    double f = l->cyc_low * x[0] + l->cyc_high * x[(n - 1) * s];
    for (int i = 0; i < n; i++) x[i * s] -= f * l->cyc[i];
}

/* The forward and back sweeps of line_solve on BLOCK_ROWS rows at once: independent recurrences whose
 * last values stay in registers. */
static inline __attribute__((always_inline)) void solve_rows(const Line *l, double *const *y) {
    const int n = l->n;
    const double a = l->a;
    double v[BLOCK_ROWS];
    for (int b = 0; b < BLOCK_ROWS; b++) v[b] = y[b][0] *= l->inv[0];
    for (int i = 1; i < n; i++) {
        double inv = l->inv[i];
#pragma GCC unroll 8
        for (int b = 0; b < BLOCK_ROWS; b++) y[b][i] = v[b] = (y[b][i] + a * v[b]) * inv;
    }
    for (int i = n - 2; i >= 0; i--) {
        double gain = l->gain[i];
#pragma GCC unroll 8
        for (int b = 0; b < BLOCK_ROWS; b++) y[b][i] = v[b] = y[b][i] + gain * v[b];
    }
}

/* First half on rows j0 <= j < j1: Y = (I - a Dx)^-1 (I + a Dy) X (X's ghost rows filled). */
__attribute__((target_clones("avx2", "default")))
static void half_x(const Plume *p, const Line *l, const double *X, double *Y, int j0, int j1) {
    const ptrdiff_t s = p->stride;
    const int n = l->n;
    const double a = l->a, e = 1 - 2 * a;
    for (int j = j0; j < j1; j += BLOCK_ROWS) {
        int rows = j1 - j < BLOCK_ROWS ? j1 - j : BLOCK_ROWS;
        double *y[BLOCK_ROWS];
        for (int b = 0; b < rows; b++) {
            const double *restrict x = X + AT(p, 0, j + b);
            double *restrict row = Y + AT(p, 0, j + b);
            for (int i = 0; i < n; i++) row[i] = e * x[i] + a * (x[i - s] + x[i + s]);
            y[b] = row;
        }
        if (rows < BLOCK_ROWS || l->periodic) {
            for (int b = 0; b < rows; b++) line_solve(l, y[b], 1);
        } else {
            solve_rows(l, y);
        }
    }
}

/* Second half on columns i0 <= i < i1: Z = (I - a Dy)^-1 (I + a Dx) Y (Y's ghost columns filled);
 * returns the lowest value of Z there. */
__attribute__((target_clones("avx2", "default")))
static double half_y(const Plume *p, const Line *l, const double *Y, double *Z, int i0, int i1) {
    const ptrdiff_t s = p->stride;
    const int n = l->n, count = i1 - i0;
    const double a = l->a, e = 1 - 2 * a;
    {
        const double *restrict y = Y + AT(p, i0, 0);
        double *restrict z = Z + AT(p, i0, 0);
        for (int q = 0; q < count; q++) z[q] = (e * y[q] + a * (y[q - 1] + y[q + 1])) * l->inv[0];
    }
    for (int j = 1; j < n; j++) {
        const double *restrict y = Y + AT(p, i0, j);
        double *restrict z = Z + AT(p, i0, j);
        const double *restrict below = z - s;
        double inv = l->inv[j];
        for (int q = 0; q < count; q++) z[q] = (e * y[q] + a * (y[q - 1] + y[q + 1]) + a * below[q]) * inv;
    }
    double low[BLOCK_COLUMNS]; /* the lowest value of each column (an elementwise min vectorises) */
    const double *top = Z + AT(p, i0, n - 1);
    for (int q = 0; q < count; q++) low[q] = top[q];
    for (int j = n - 2; j >= 0; j--) {
        double *restrict z = Z + AT(p, i0, j);
        const double *restrict above = z + s;
        double gain = l->gain[j];
        for (int q = 0; q < count; q++) {
            z[q] += gain * above[q];
            low[q] = z[q] < low[q] ? z[q] : low[q];
        }
    }
    if (l->periodic) {
        double f[BLOCK_COLUMNS];
        const double *first = Z + AT(p, i0, 0), *last = Z + AT(p, i0, n - 1);
        for (int q = 0; q < count; q++) f[q] = l->cyc_low * first[q] + l->cyc_high * last[q], low[q] = INFINITY;
        for (int j = 0; j < n; j++) {
            double *restrict z = Z + AT(p, i0, j), c = l->cyc[j];
            for (int q = 0; q < count; q++) {
                z[q] -= f[q] * c;
                low[q] = z[q] < low[q] ? z[q] : low[q];
            }
        }
    }
    double lowest = INFINITY;
    for (int q = 0; q < count; q++) lowest = low[q] < lowest ? low[q] : lowest;
    return lowest;
}

/* Add the solution of the line system for a deposit's two cells on row (axis 0) or column (axis 1)
 * `line` of f: the source's share of an implicit half (the solves are linear). */
static void solve_deposit(const Plume *p, const Line *l, int axis, int line, int at, double first, double second,
                          double *f) {
    double *x = p->scratch;
    memset(x, 0, sizeof(double) * (size_t)l->n);
    x[at] = first;
    x[at + 1] = second;
    line_solve(l, x, 1);
    ptrdiff_t s = axis == 0 ? 1 : p->stride;
    double *target = f + (axis == 0 ? AT(p, 0, line) : AT(p, line, 0));
    for (int i = 0; i < l->n; i++) target[i * s] += x[i];
}

/* Diffusive mass (per dx^2, over a) through the clean-ghost sides of the lines along `axis` of f. */
static double edge_outflow(const Plume *p, const double *f, int axis, int mode_low, int mode_high) {
    int n = axis == 0 ? p->nx : p->ny, lines = axis == 0 ? p->ny : p->nx;
    double out = 0;
    for (int q = 0; q < lines; q++) {
        const double *x = f + (axis == 0 ? AT(p, 0, q) : AT(p, q, 0));
        ptrdiff_t s = axis == 0 ? 1 : p->stride;
        if (mode_low == GHOST_ZERO) out += x[0];
        if (mode_high == GHOST_ZERO) out += x[(n - 1) * s];
    }
    return out;
}

/* One Peaceman-Rachford step of dt from X into Z (through W) with the deposit d (NULL: none); returns the
 * lowest value of Z and adds the diffusive outflow (mass) to *out. */
static double adi_step(Plume *p, const Line *lx, const Line *ly, double *X, double *W, double *Z,
                       const Deposit *d, double *out) {
    int nx = p->nx, ny = p->ny;
    bool threaded = p->threads > 1 && (double)nx * ny >= THREADED_CELLS;
    fill_y_ghosts(p, X, ly->mode_low, ly->mode_high);
    int row_blocks = (ny + BLOCK_ROWS - 1) / BLOCK_ROWS;
#pragma omp parallel for schedule(static) num_threads(p->threads) if (threaded)
    for (int b = 0; b < row_blocks; b++)
        half_x(p, lx, X, W, b * BLOCK_ROWS, (b + 1) * BLOCK_ROWS < ny ? (b + 1) * BLOCK_ROWS : ny);
    if (d) {
        solve_deposit(p, lx, 0, d->j, d->i, 0.5 * d->amount[0], 0.5 * d->amount[1], W);
        solve_deposit(p, lx, 0, d->j + 1, d->i, 0.5 * d->amount[2], 0.5 * d->amount[3], W);
    }
    double a = lx->a, flow = edge_outflow(p, X, 1, ly->mode_low, ly->mode_high);
    flow += 2 * edge_outflow(p, W, 0, lx->mode_low, lx->mode_high); /* implicit in the first half, explicit in the second */
    fill_x_ghosts(p, W, lx->mode_low, lx->mode_high);
    int width = CHUNK_BYTES / (int)sizeof(double) / ny / 4 * 4;
    width = width < 8 ? 8 : (width > BLOCK_COLUMNS ? BLOCK_COLUMNS : width);
    int chunks = (nx + width - 1) / width;
    double lowest = INFINITY;
#pragma omp parallel for schedule(static) num_threads(p->threads) if (threaded) reduction(min : lowest)
    for (int c = 0; c < chunks; c++) {
        double low = half_y(p, ly, W, Z, c * width, (c + 1) * width < nx ? (c + 1) * width : nx);
        lowest = low < lowest ? low : lowest;
    }
    if (d) {
        solve_deposit(p, ly, 1, d->i, d->j, 0.5 * d->amount[0], 0.5 * d->amount[2], Z);
        solve_deposit(p, ly, 1, d->i + 1, d->j, 0.5 * d->amount[1], 0.5 * d->amount[3], Z);
    }
    flow += edge_outflow(p, Z, 1, ly->mode_low, ly->mode_high);
    *out += a * flow * p->dx * p->dx;
    return lowest;
}

/* land_file: the line system of (I - a D) along a line of n cells whose faces (n + 1, `os` apart from o) have
 * the openness o: -a o[i] x[i-1] + (1 + a (o[i] + o[i+1])) x[i] - a o[i+1] x[i+1] = d[i], an end face on the
 * diagonal only when its ghost is clean (GHOST_ZERO; a zero-flux ghost adds nothing), as line_setup's ends.
 * Solved in place on x[0], x[s], ... (Thomas; the diagonal is >= 1, so a land cell, all faces closed,
 * keeps its 0, and a line cut by land splits into independent pieces). */
static void land_line_solve(const Plume *p, double a, const double *o, ptrdiff_t os, int n, int mode_low,
                            int mode_high, double *x, ptrdiff_t s) {
    double *gain = p->line_work;
    double low_face = mode_low == GHOST_ZERO ? o[0] : 0, high_face = mode_high == GHOST_ZERO ? o[n * os] : 0;
    double below = 0;
    for (int i = 0; i < n; i++) {
        double lower = i > 0 ? a * o[i * os] : 0, upper = i < n - 1 ? a * o[(i + 1) * os] : 0;
        double diag = 1 + (i > 0 ? lower : a * low_face) + (i < n - 1 ? upper : a * high_face);
        double beta = diag - lower * (i > 0 ? gain[i - 1] : 0);
        below = (x[i * s] + lower * below) / beta;
        x[i * s] = below;
        gain[i] = upper / beta;
    }
    for (int i = n - 2; i >= 0; i--) x[i * s] += gain[i] * x[(i + 1) * s];
}

/* adi_step() with land (land_file): the explicit halves in the flux form of diffuse_land, the implicit ones
 * land_line_solve's, serial. Returns the lowest value of Z and adds the diffusive outflow to *out (the land
 * cells on an edge hold 0 and add nothing). */
static double adi_step_land(Plume *p, double a, const int modes[4], double *X, double *W, double *Z,
                            const Deposit *d, double *out) {
    const int nx = p->nx, ny = p->ny;
    const ptrdiff_t s = p->stride;
    fill_y_ghosts(p, X, modes[2], modes[3]);
    for (int j = 0; j < ny; j++) {
        const double *x = X + AT(p, 0, j), *south = p->open_y + (size_t)j * nx, *north = south + nx;
        double *y = W + AT(p, 0, j);
        for (int i = 0; i < nx; i++) y[i] = x[i] + a * (south[i] * (x[i - s] - x[i]) + north[i] * (x[i + s] - x[i]));
        land_line_solve(p, a, p->open_x + (size_t)j * (nx + 1), 1, nx, modes[0], modes[1], y, 1);
    }
    double *line = p->scratch;
    if (d) {
        for (int q = 0; q < 2; q++) {
            memset(line, 0, sizeof(double) * (size_t)nx);
            line[d->i] = 0.5 * d->amount[2 * q], line[d->i + 1] = 0.5 * d->amount[2 * q + 1];
            land_line_solve(p, a, p->open_x + (size_t)(d->j + q) * (nx + 1), 1, nx, modes[0], modes[1], line, 1);
            double *target = W + AT(p, 0, d->j + q);
            for (int i = 0; i < nx; i++) target[i] += line[i];
        }
    }
    double flow = edge_outflow(p, X, 1, modes[2], modes[3]) + 2 * edge_outflow(p, W, 0, modes[0], modes[1]);
    fill_x_ghosts(p, W, modes[0], modes[1]);
    for (int j = 0; j < ny; j++) {
        const double *y = W + AT(p, 0, j), *ox = p->open_x + (size_t)j * (nx + 1);
        double *z = Z + AT(p, 0, j);
        for (int i = 0; i < nx; i++) z[i] = y[i] + a * (ox[i] * (y[i - 1] - y[i]) + ox[i + 1] * (y[i + 1] - y[i]));
    }
    for (int i = 0; i < nx; i++)
        land_line_solve(p, a, p->open_y + i, nx, ny, modes[2], modes[3], Z + AT(p, i, 0), s);
    double lowest = INFINITY; /* before the source's share, as adi_step's (that share is >= 0) */
    for (int j = 0; j < ny; j++) {
        const double *z = Z + AT(p, 0, j);
        for (int i = 0; i < nx; i++) lowest = z[i] < lowest ? z[i] : lowest;
    }
    if (d) {
        for (int q = 0; q < 2; q++) {
            memset(line, 0, sizeof(double) * (size_t)ny);
            line[d->j] = 0.5 * d->amount[q], line[d->j + 1] = 0.5 * d->amount[q + 2];
            land_line_solve(p, a, p->open_y + d->i + q, nx, ny, modes[2], modes[3], line, 1);
            double *target = Z + AT(p, d->i + q, 0);
            for (int j = 0; j < ny; j++) target[j * s] += line[j];
        }
    }
    flow += edge_outflow(p, Z, 1, modes[2], modes[3]);
    *out += a * flow * p->dx * p->dx;
    return lowest;
}

/* The uniform diffusion and the source over interval a of the advance (scheme adi), in place on p->c, in
 * n steps, n = n0, 2 n0, 4 n0, ... the first that keeps the field >= 0 (or has a <= 1/2); n0 is 1 for the
 * advance's first interval, then the last interval's n, halved if that n was its first attempt (so an
 * advance of many intervals, the spin-up, does not redo each from 1). Stops after a step once
 * *spent reaches budget (the attempt resumes from s); true when the interval is done. */
static bool adi_diffuse(ModelInstance *m, Plume *p, Advance *s, int boundary, const double out[4], double budget,
                        double *spent, Tally *tally) {
    double dt = s->dt_a, t0 = s->t + s->a * dt, r = m->r[R_k] * dt / (p->dx * p->dx);
    int west = side_mode(boundary, out[0]), east = side_mode(boundary, out[1]);
    int south = side_mode(boundary, out[2]), north = side_mode(boundary, out[3]);
    if (s->tries == 0) {
        s->tries = s->first_tries > 0 ? s->first_tries : 1;
        s->first_tries = s->tries, s->d = 0, s->lowest = INFINITY, s->attempt = (Tally){0, 0, 0};
    }
    for (;;) {
        int n = s->tries;
        Line lx, ly;
        line_setup(&lx, p->nx, 0.5 * r / n, west, east, p->lines);
        line_setup(&ly, p->ny, 0.5 * r / n, south, north, p->lines + 3 * p->nx);
        while (s->d < n) {
            int q = s->d++;
            Deposit d;
            bool source = release(m, p, t0 + (q + 0.5) * dt / n, dt / n, s->spinup, &s->attempt, &d);
            int modes[4] = {west, east, south, north};
            double low = p->land ? adi_step_land(p, 0.5 * r / n, modes, q == 0 ? p->c : p->z, p->w, p->z,
                                                 source ? &d : NULL, &s->attempt.mass_out)
                                 : adi_step(p, &lx, &ly, q == 0 ? p->c : p->z, p->w, p->z, source ? &d : NULL,
                                            &s->attempt.mass_out);
            s->lowest = low < s->lowest ? low : s->lowest;
            *spent += 4.0 * (double)p->nx * p->ny; /* four passes a step */
            if (s->d < n && *spent >= budget) return false;
        }
        if (s->lowest >= 0 || r / n <= 1) break;
        s->tries *= 2, s->d = 0, s->lowest = INFINITY, s->attempt = (Tally){0, 0, 0};
    }
    double *t = p->c;
    p->c = p->z;
    p->z = t;
    tally->mass_out += s->attempt.mass_out;
    tally->mass_released += s->attempt.mass_released;
    tally->substeps += s->tries;
    s->first_tries = s->tries == s->first_tries ? (s->tries > 1 ? s->tries / 2 : 1) : s->tries;
    s->tries = 0;
    s->d = 0;
    return true;
}

/* ------------------------------------------------------------------------- time stepping ---- */


/* Plan the advance from t to t + h; spin-up keeps the source on at its initial position; `mixing`: the
 * prop-wash inside it (Strang-wise around each interval's diffusion). */
static void advance_begin(ModelInstance *m, Plume *p, double t, double h, bool spinup, bool mixing, Advance *s) {
    double speed = hypot(m->r[R_current_u0], m->r[R_current_v0]), strain = 0, dx = p->dx, end = t + h;
    if (p->turb) { /* the piece within the bracket of t; its slices' own largest speed and strain */
        long k = turbulence_bracket(p->turb, t);
        double piece_end = (double)(k + 1) * p->turb->update;
        if (piece_end < end) h = piece_end - t;
        turbulence_hold(m, p, k);
    }
    if (p->field) field_bounds(p->field, t, t + h, &speed, &strain);
    if (p->turb) { /* |a + b| <= |a| + |b| at each face; a blend lies between its slices */
        Turbulence *tb = p->turb;
        speed += fmax(tb->held_slice[0].speed, tb->held_slice[1].speed);
        strain += fmax(tb->held_slice[0].strain, tb->held_slice[1].strain);
    }
    memset(s, 0, sizeof *s);
    s->t = t;
    s->h = h;
    s->end = end;
    s->spinup = spinup;
    s->n_a = (int)ceil(h * speed / (COURANT * dx));
    int n_strain = (int)ceil(h * strain / COURANT); /* current_file: a cell's two faces differ by <= COURANT */
    if (s->n_a < n_strain) s->n_a = n_strain;
    if (s->n_a < 1) s->n_a = 1;
    s->dt_a = h / s->n_a;
    /* prop-wash: half of the interval before the uniform diffusion and half after (Strang) */
    s->mixing = mixing && m->b[B_vessel_mixing] && !spinup && prepare_mixing(p, m, 0.5 * s->dt_a);
    double k = m->r[R_k];
    s->adi = m->i[I_scheme] == SCHEME_ADI;
    s->n_d = s->adi ? 1 : (int)ceil(s->dt_a * k / (DIFFUSION_NUMBER * dx * dx));
    if (s->n_d < 1) s->n_d = 1;
    s->dt = s->dt_a / s->n_d;
    s->r = k * s->dt / (dx * dx);
}

/* turbulence: begin the next piece of an advance whose piece is done; false when the whole advance is. */
static bool advance_more(ModelInstance *m, Plume *p, Advance *s) {
    double t = s->t + s->h, end = s->end;
    if (!p->turb || !(end - t > 1e-9 * p->turb->update)) return false;
    bool spinup = s->spinup, mixing = s->mixing;
    advance_begin(m, p, t, end - t, spinup, mixing, s);
    return true;
}

/* Fraction of the planned advance done, counting an advection part as 2 sub-steps. */
static double advance_fraction(const Advance *s) {
    bool even = s->a % 2 == 0; /* advection first */
    double done = (double)s->a * (s->n_d + 2) + (s->part == 1 ? (even ? 2 : s->n_d) : 0);
    if (even == (s->part == 1) && !s->adi) done += s->d; /* in the diffusion part */
    return done / ((double)s->n_a * (s->n_d + 2));
}

/* Do about `budget` cell updates of the planned advance (at least one sub-step); true when it is done. */
static bool advance_run(ModelInstance *m, Plume *p, Advance *s, double budget, Tally *tally) {
    int boundary = m->i[I_boundary];
    double cells = (double)p->nx * p->ny, spent = 0;
    while (s->a < s->n_a) {
        if (spent >= budget) return false;
        int a = s->a;
        double u = 0, v = 0, t_mid = s->t + (a + 0.5) * s->dt_a, out[4];
        CurrentField *f = p->field;
        if (p->turb) {
            f = turbulence_faces(m, p, t_mid, s->dt_a);
            memcpy(out, f->side_out, sizeof out);
        } else if (f) {
            field_faces(p, t_mid, s->dt_a);
            memcpy(out, f->side_out, sizeof out);
        } else {
            current_at(m, t_mid, &u, &v);
            out[0] = -u, out[1] = u, out[2] = -v, out[3] = v;
        }
        bool advect_now = (s->part == 0) == (a % 2 == 0);
        if (advect_now) {
            int first = a % 2 == 0 ? 0 : 1; /* x then y, or y then x */
            for (int sweep = 0; sweep < 2; sweep++) {
                int axis = sweep == 0 ? first : 1 - first;
                double nu = (axis == 0 ? u : v) * s->dt_a / p->dx;
                if (f ? !(axis == 0 ? f->moves_x : f->moves_y) : nu == 0) continue;
                if (f) fill_ghosts_field(p, f, boundary);
                else fill_ghosts(p, boundary, out);
                tally->mass_out += s->adi ? advect_threaded(p, axis, nu, f, boundary) : advect(p, axis, nu, f, boundary);
            }
            spent += 2 * cells;
        } else if (s->adi) {
            if (s->tries == 0 && s->mixing) vessel_mixing(p);
            if (!adi_diffuse(m, p, s, boundary, out, budget, &spent, tally)) return false;
            if (s->mixing) vessel_mixing(p);
        } else {
            if (s->d == 0 && s->mixing) vessel_mixing(p);
            for (; s->d < s->n_d && spent < budget; s->d++) {
                long tick = (long)a * s->n_d + s->d;
                fill_ghosts(p, boundary, out);
                tally->mass_out += p->land ? diffuse_land(p, s->r, boundary) : diffuse(p, s->r, boundary);
                Deposit d;
                if (release(m, p, s->t + (tick + 0.5) * s->dt, s->dt, s->spinup, tally, &d)) deposit(p, p->w, &d);
                swap_fields(p);
                tally->substeps++;
                spent += cells;
            }
            if (s->d < s->n_d) return false;
            if (s->mixing) vessel_mixing(p);
            s->d = 0;
        }
        if (++s->part == 2) {
            s->part = 0;
            s->a++;
        }
    }
    return true;
}

/* The sum of row j in eight partial sums: independent additions that pipeline and vectorise. */
__attribute__((target_clones("avx2", "default")))
static double row_sum(const Plume *p, int j) {
    const double *c = p->c + AT(p, 0, j);
    double part[8] = {0, 0, 0, 0, 0, 0, 0, 0};
    int i = 0;
    for (; i + 8 <= p->nx; i += 8)
        for (int q = 0; q < 8; q++) part[q] += c[i + q];
    for (; i < p->nx; i++) part[0] += c[i];
    return ((part[0] + part[4]) + (part[1] + part[5])) + ((part[2] + part[6]) + (part[3] + part[7]));
}

/* The rows' sums (shared among the threads on a large adi grid, into p->scratch) added in row order: the
 * same bits whatever the thread count. */
static double field_mass(const Plume *p) {
    double sum = 0;
    if (p->scratch && p->threads > 1 && (double)p->nx * p->ny >= THREADED_CELLS) {
#pragma omp parallel for schedule(static) num_threads(p->threads)
        for (int j = 0; j < p->ny; j++) p->scratch[j] = row_sum(p, j);
        for (int j = 0; j < p->ny; j++) sum += p->scratch[j];
    } else {
        for (int j = 0; j < p->ny; j++) sum += row_sum(p, j);
    }
    return sum * p->dx * p->dx;
}

/* ------------------------------------------------------------------------- snapshots ---- */

static bool write_frame(Plume *p, double t) {
    bool ok = fwrite(&t, sizeof t, 1, p->snapshot) == 1;
    for (int j = 0; ok && j < p->ny; j++)
        ok = fwrite(p->c + AT(p, 0, j), sizeof(double), (size_t)p->nx, p->snapshot) == (size_t)p->nx;
    return ok && fflush(p->snapshot) == 0;
}

static bool open_snapshots(ModelInstance *m, Plume *p) {
    const char *path = m->s[S_snapshot_file];
    p->snapshot = fopen(path, "wb");
    if (!p->snapshot) {
        model_log(m, MODEL_ERROR, "parameter snapshot_file = '%s' cannot be opened for writing (%s)", path,
                  strerror(errno));
        return false;
    }
    int sizes[2] = {p->nx, p->ny};
    double grid[3] = {p->xc0, p->yc0, p->dx};
    bool ok = fwrite(SNAPSHOT_MAGIC, 1, 8, p->snapshot) == 8 && fwrite(sizes, sizeof(int), 2, p->snapshot) == 2
              && fwrite(grid, sizeof(double), 3, p->snapshot) == 3 && write_frame(p, m->start_time);
    if (!ok) model_log(m, MODEL_ERROR, "snapshot_file '%s': write failed (%s)", path, strerror(errno));
    return ok;
}

/* ------------------------------------------------------------------------- parameters ---- */

#define FAIL(...)                                  \
    do {                                           \
        model_log(m, MODEL_ERROR, __VA_ARGS__);    \
        return false;                              \
    } while (0)

static bool inside(const ModelInstance *m, double x, double y) {
    return x >= m->r[R_x_min] && x <= m->r[R_x_max] && y >= m->r[R_y_min] && y <= m->r[R_y_max];
}

/* Where the water at (x, y) at the start time is at time t (the uniform, turning current, or the
 * current_file's field: 1000 steps of the current at the point). */
static void carried(const ModelInstance *m, const CurrentField *f, double t, double *x, double *y) {
    int n = 1000;
    double dt = (t - m->start_time) / n;
    for (int s = 0; s < n; s++) {
        double u, v;
        current_at_point(m, f, *x, *y, m->start_time + (s + 0.5) * dt, &u, &v);
        *x += u * dt;
        *y += v * dt;
    }
}

static bool check_parameters(ModelInstance *m, const CurrentField *f, int *nx, int *ny) {
    /* each parameter's own limit (model.toml) is checked by the glue first: here the relations */
    double dx = m->r[R_dx], width = m->r[R_x_max] - m->r[R_x_min], height = m->r[R_y_max] - m->r[R_y_min];
    if (!(width > 0)) FAIL("parameters x_min = %g, x_max = %g: x_max must exceed x_min", m->r[R_x_min], m->r[R_x_max]);
    if (!(height > 0)) FAIL("parameters y_min = %g, y_max = %g: y_max must exceed y_min", m->r[R_y_min], m->r[R_y_max]);
    double cells_x = round(width / dx), cells_y = round(height / dx);
    if (fabs(cells_x * dx - width) > 1e-9 * width || fabs(cells_y * dx - height) > 1e-9 * height)
        FAIL("parameter dx = %g must divide the domain %g m x %g m into whole cells", dx, width, height);
    if (cells_x < 4 || cells_y < 4 || cells_x * cells_y > 4e7)
        FAIL("parameter dx = %g gives %g x %g cells; expected at least 4 x 4 and at most 4e7", dx, cells_x, cells_y);
    if (!(m->r[R_min_feature_size] >= 2 * dx))
        FAIL("parameter dx = %g is too coarse: min_feature_size = %g must be >= 2*dx", dx, m->r[R_min_feature_size]);
    if (m->r[R_puff_mass] > 0 && !(m->r[R_puff_width] >= dx))
        FAIL("parameter puff_width = %g must be >= dx = %g to be resolved", m->r[R_puff_width], dx);
    if (m->b[B_vessel_mixing]) {
        if (!(m->r[R_vessel_mixing_radius] >= dx))
            FAIL("parameter vessel_mixing_radius = %g must be >= dx = %g", m->r[R_vessel_mixing_radius], dx);
    }
    double half = 0.5 * dx, xs = m->r[R_source_x], ys = m->r[R_source_y];
    bool source_inside = xs >= m->r[R_x_min] + half && xs <= m->r[R_x_max] - half && ys >= m->r[R_y_min] + half
                         && ys <= m->r[R_y_max] - half;
    if (m->r[R_release_rate] > 0 && !source_inside)
        FAIL("parameters source_x = %g, source_y = %g: the source must lie inside the domain [%g, %g] x [%g, %g] "
             "(at least dx/2 from the edges)", xs, ys, m->r[R_x_min], m->r[R_x_max], m->r[R_y_min], m->r[R_y_max]);
    if (m->r[R_puff_mass] > 0 && !inside(m, m->r[R_puff_x], m->r[R_puff_y]))
        FAIL("parameters puff_x = %g, puff_y = %g: the puff centre must lie inside the domain", m->r[R_puff_x],
             m->r[R_puff_y]);
    if (m->i[I_boundary] == BOUNDARY_OPEN && m->stop_time_defined && m->stop_time > m->start_time) {
        double t_end = m->stop_time;
        if (m->r[R_puff_mass] > 0) {
            double x = m->r[R_puff_x], y = m->r[R_puff_y];
            carried(m, f, t_end, &x, &y);
            if (!inside(m, x, y))
                FAIL("domain too small for the run: the current carries the puff centre to (%g, %g) m by the stop "
                     "time %g s, outside [%g, %g] x [%g, %g]", x, y, t_end, m->r[R_x_min], m->r[R_x_max],
                     m->r[R_y_min], m->r[R_y_max]);
        }
        double xe = xs + m->r[R_source_drift_u] * (t_end - m->start_time);
        double ye = ys + m->r[R_source_drift_v] * (t_end - m->start_time);
        if (m->r[R_release_rate] > 0 && !inside(m, xe, ye))
            FAIL("domain too small for the run: the drifting source reaches (%g, %g) m by the stop time %g s",
                 xe, ye, t_end);
    }
    *nx = (int)cells_x;
    *ny = (int)cells_y;
    return true;
}

/* ------------------------------------------------------------------- current_file ---- */

#define CURRENT_MAGIC "PLUMECU1"

static void free_field(ModelInstance *m, CurrentField *f) {
    if (!f) return;
    void *arrays[] = {f->x, f->y, f->t, f->u, f->v, f->speed, f->strain, f->slice_u[0], f->slice_u[1],
                      f->slice_v[0], f->slice_v[1], f->nu_x, f->nu_y, f->sign_x, f->sign_y, f->cell_x[0],
                      f->cell_x[1], f->cell_y[0], f->cell_y[1], f->weight_x[0], f->weight_x[1], f->weight_y[0],
                      f->weight_y[1]};
    for (size_t q = 0; q < sizeof arrays / sizeof *arrays; q++) m->callbacks.freeMemory(arrays[q]);
    m->callbacks.freeMemory(f);
}

static bool increasing(const double *a, int n) {
    for (int q = 0; q < n; q++)
        if (!isfinite(a[q]) || (q > 0 && !(a[q] > a[q - 1]))) return false;
    return true;
}

/* Read current_file (format in readme.md) into *field; false with a message naming the file. */
static bool load_field(ModelInstance *m, CurrentField **field) {
    const char *path = m->s[S_current_file];
    *field = NULL;
    FILE *file = fopen(path, "rb");
    if (!file) FAIL("parameter current_file = '%s' cannot be opened (%s)", path, strerror(errno));
    char magic[8];
    int32_t sizes[3];
    bool ok = fread(magic, 1, 8, file) == 8 && memcmp(magic, CURRENT_MAGIC, 8) == 0
              && fread(sizes, sizeof(int32_t), 3, file) == 3;
    if (!ok || sizes[0] < 2 || sizes[1] < 2 || sizes[2] < 1 || (double)sizes[0] * sizes[1] * sizes[2] > 1e8) {
        fclose(file);
        FAIL("parameter current_file = '%s': not a current file (expected the header \"%s\", then nx >= 2, "
             "ny >= 2, nt >= 1; written by plumecosim.mission.currents)", path, CURRENT_MAGIC);
    }
    CurrentField *f = allocate(m, 1, sizeof(CurrentField));
    if (!f) {
        fclose(file);
        FAIL("out of memory for current_file '%s'", path);
    }
    *field = f;
    f->nx = sizes[0], f->ny = sizes[1], f->nt = sizes[2], f->k0 = -1, f->nu_t = f->nu_dt = NAN;
    size_t slice = (size_t)f->nx * f->ny, values = slice * f->nt;
    f->x = allocate(m, f->nx, sizeof(double));
    f->y = allocate(m, f->ny, sizeof(double));
    f->t = allocate(m, f->nt, sizeof(double));
    f->u = allocate(m, values, sizeof(double));
    f->v = allocate(m, values, sizeof(double));
    f->speed = allocate(m, f->nt, sizeof(double));
    f->strain = allocate(m, f->nt, sizeof(double));
    if (!f->x || !f->y || !f->t || !f->u || !f->v || !f->speed || !f->strain) {
        fclose(file);
        FAIL("out of memory for current_file '%s' (%d x %d x %d)", path, f->nx, f->ny, f->nt);
    }
    ok = fread(f->x, sizeof(double), f->nx, file) == (size_t)f->nx
         && fread(f->y, sizeof(double), f->ny, file) == (size_t)f->ny
         && fread(f->t, sizeof(double), f->nt, file) == (size_t)f->nt
         && fread(f->u, sizeof(double), values, file) == values && fread(f->v, sizeof(double), values, file) == values
         && fgetc(file) == EOF;
    fclose(file);
    if (!ok) FAIL("parameter current_file = '%s': expected %zu values after the header, found a different size",
                  path, f->nx + f->ny + f->nt + 2 * values);
    const char *axes[3] = {"x", "y", "time"};
    const double *axis[3] = {f->x, f->y, f->t};
    int lengths[3] = {f->nx, f->ny, f->nt};
    for (int q = 0; q < 3; q++)
        if (!increasing(axis[q], lengths[q]))
            FAIL("parameter current_file = '%s': its %s axis is not finite and strictly increasing", path, axes[q]);
    for (size_t q = 0; q < values; q++)
        if (!isfinite(f->u[q]) || !isfinite(f->v[q]))
            FAIL("parameter current_file = '%s': value %zu of u or v is not finite", path, q);
    for (int k = 0; k < f->nt; k++) {
        const double *u = f->u + k * slice, *v = f->v + k * slice;
        double speed = 0, strain = 0;
        for (int j = 0; j < f->ny; j++)
            for (int i = 0; i < f->nx; i++) {
                size_t q = (size_t)j * f->nx + i;
                double s = hypot(u[q], v[q]);
                speed = s > speed ? s : speed;
                if (i + 1 < f->nx) {
                    double g = fabs(u[q + 1] - u[q]) / (f->x[i + 1] - f->x[i]);
                    strain = g > strain ? g : strain;
                }
                if (j + 1 < f->ny) {
                    double g = fabs(v[q + f->nx] - v[q]) / (f->y[j + 1] - f->y[j]);
                    strain = g > strain ? g : strain;
                }
            }
        f->speed[k] = speed, f->strain[k] = strain;
    }
    if (!(f->x[0] <= m->r[R_x_min] && f->x[f->nx - 1] >= m->r[R_x_max] && f->y[0] <= m->r[R_y_min]
          && f->y[f->ny - 1] >= m->r[R_y_max]))
        FAIL("parameter current_file = '%s' covers [%g, %g] x [%g, %g] m; expected it to cover the domain "
             "[%g, %g] x [%g, %g] m", path, f->x[0], f->x[f->nx - 1], f->y[0], f->y[f->ny - 1], m->r[R_x_min],
             m->r[R_x_max], m->r[R_y_min], m->r[R_y_max]);
    double first = m->start_time - m->r[R_spinup_time], last = m->stop_time_defined ? m->stop_time : m->start_time;
    if (f->nt > 1 && (first < f->t[0] || last > f->t[f->nt - 1]))
        FAIL("parameter current_file = '%s' has times [%g, %g] s; expected them to cover the run's [%g, %g] s "
             "(the spin-up from start - spinup_time to the stop time)", path, f->t[0], f->t[f->nt - 1], first, last);
    return true;
}

/* The face arrays of a loaded field for the grid nx x ny of cells dx from (x_min, y_min), and the file's
 * cell of each column and row of faces. */
static bool allocate_faces(ModelInstance *m, CurrentField *f, int nx, int ny, double dx) {
    size_t count_x = (size_t)(nx + 1) * ny, count_y = (size_t)nx * (ny + 1);
    bool ok = true;
    for (int q = 0; q < 2; q++) {
        f->slice_u[q] = allocate(m, count_x, sizeof(double));
        f->slice_v[q] = allocate(m, count_y, sizeof(double));
        f->cell_x[q] = allocate(m, nx + 1, sizeof(int));
        f->cell_y[q] = allocate(m, ny + 1, sizeof(int));
        f->weight_x[q] = allocate(m, nx + 1, sizeof(double));
        f->weight_y[q] = allocate(m, ny + 1, sizeof(double));
        ok = ok && f->slice_u[q] && f->slice_v[q] && f->cell_x[q] && f->cell_y[q] && f->weight_x[q] && f->weight_y[q];
    }
    f->nu_x = allocate(m, count_x, sizeof(double));
    f->nu_y = allocate(m, count_y, sizeof(double));
    f->sign_x = allocate(m, ny + 1, 1);
    f->sign_y = allocate(m, ny + 1, 1);
    if (!ok || !f->nu_x || !f->nu_y || !f->sign_x || !f->sign_y) return false;
    double x_min = m->r[R_x_min], y_min = m->r[R_y_min];
    for (int i = 0; i <= nx; i++) { /* x faces, then centres (the y faces' columns) */
        axis_cell(f->x, f->nx, x_min + i * dx, &f->cell_x[0][i], &f->weight_x[0][i]);
        axis_cell(f->x, f->nx, x_min + (i + 0.5) * dx, &f->cell_x[1][i], &f->weight_x[1][i]);
    }
    for (int j = 0; j <= ny; j++) { /* centres (the x faces' rows), then y faces */
        axis_cell(f->y, f->ny, y_min + (j + 0.5) * dx, &f->cell_y[0][j], &f->weight_y[0][j]);
        axis_cell(f->y, f->ny, y_min + j * dx, &f->cell_y[1][j], &f->weight_y[1][j]);
    }
    return true;
}

/* ------------------------------------------------------------------------- land_file ---- */

#define LAND_MAGIC "PLUMELM1"

/* Read land_file (format in readme.md) for the grid nx x ny and set the faces' openness; false with a
 * message naming the file. */
static bool load_land(ModelInstance *m, Plume *p) {
    const char *path = m->s[S_land_file];
    int nx = p->nx, ny = p->ny;
    FILE *file = fopen(path, "rb");
    if (!file) FAIL("parameter land_file = '%s' cannot be opened (%s)", path, strerror(errno));
    char magic[8];
    int32_t sizes[2];
    double grid[3];
    bool ok = fread(magic, 1, 8, file) == 8 && memcmp(magic, LAND_MAGIC, 8) == 0
              && fread(sizes, sizeof(int32_t), 2, file) == 2 && fread(grid, sizeof(double), 3, file) == 3;
    if (!ok) {
        fclose(file);
        FAIL("parameter land_file = '%s': not a land file (expected the header \"%s\"; written by "
             "plumecosim.mission.land)", path, LAND_MAGIC);
    }
    if (sizes[0] != nx || sizes[1] != ny || fabs(grid[0] - m->r[R_x_min]) > 1e-9 * p->dx
        || fabs(grid[1] - m->r[R_y_min]) > 1e-9 * p->dx || fabs(grid[2] - p->dx) > 1e-12 * p->dx) {
        fclose(file);
        FAIL("parameter land_file = '%s' is for %d x %d cells of %g m from (%g, %g) m; expected the plume's grid, "
             "%d x %d cells of %g m from (%g, %g) m", path, sizes[0], sizes[1], grid[2], grid[0], grid[1], nx, ny,
             p->dx, m->r[R_x_min], m->r[R_y_min]);
    }
    size_t cells = (size_t)nx * ny;
    p->land = allocate(m, cells, 1);
    p->open_x = allocate(m, (size_t)(nx + 1) * ny, sizeof(double));
    p->open_y = allocate(m, (size_t)nx * (ny + 1), sizeof(double));
    p->line_work = allocate(m, (size_t)(nx > ny ? nx : ny), sizeof(double));
    if (!p->land || !p->open_x || !p->open_y || !p->line_work) {
        fclose(file);
        FAIL("out of memory for land_file '%s'", path);
    }
    ok = fread(p->land, 1, cells, file) == cells && fgetc(file) == EOF;
    fclose(file);
    if (!ok) FAIL("parameter land_file = '%s': expected %zu cells after the header, found a different size", path,
                  cells);
    for (size_t q = 0; q < cells; q++)
        if (p->land[q] > 1) FAIL("parameter land_file = '%s': cell %zu is %d; expected 0 (water) or 1 (land)", path,
                                 q, p->land[q]);
    for (int j = 0; j < ny; j++)
        for (int i = 0; i <= nx; i++) {
            bool west = i > 0 ? !LAND(p, i - 1, j) : !LAND(p, i, j), east = i < nx ? !LAND(p, i, j) : !LAND(p, i - 1, j);
            p->open_x[(size_t)j * (nx + 1) + i] = west && east;
        }
    for (int j = 0; j <= ny; j++)
        for (int i = 0; i < nx; i++) {
            bool south = j > 0 ? !LAND(p, i, j - 1) : !LAND(p, i, j), north = j < ny ? !LAND(p, i, j) : !LAND(p, i, j - 1);
            p->open_y[(size_t)j * nx + i] = south && north;
        }
    if (m->i[I_boundary] == BOUNDARY_PERIODIC)
        FAIL("parameters land_file = '%s', boundary = 2 (periodic): land needs an open or closed boundary", path);
    double xs = m->r[R_source_x], ys = m->r[R_source_y];
    Deposit d;
    if (m->r[R_release_rate] > 0 && locate(p, xs, ys, 1, &d)
        && (LAND(p, d.i, d.j) || LAND(p, d.i + 1, d.j) || LAND(p, d.i, d.j + 1) || LAND(p, d.i + 1, d.j + 1)))
        FAIL("parameters source_x = %g, source_y = %g: the source fills a land cell of land_file '%s'; expected "
             "the four cells about it to be water", xs, ys, path);
    return true;
}

/* Whether (x, y) lies in a land cell (false outside the domain or without land). */
static bool on_land(const ModelInstance *m, const Plume *p, double x, double y) {
    if (!p->land || !isfinite(x) || !isfinite(y) || !inside(m, x, y)) return false;
    int i = (int)floor((x - m->r[R_x_min]) / p->dx), j = (int)floor((y - m->r[R_y_min]) / p->dx);
    i = i < 0 ? 0 : (i > p->nx - 1 ? p->nx - 1 : i);
    j = j < 0 ? 0 : (j > p->ny - 1 ? p->ny - 1 : j);
    return LAND(p, i, j);
}

/* ------------------------------------------------------------------------- interface ---- */

/* fmpy unloads an FMU's library at freeInstance while OpenMP's worker threads live on in libgomp: keep
 * libgomp loaded (an unclosed handle) so that unloading the FMU cannot unmap it under them. */
/* ------------------------------------------------------------------------ turbulence ---- */

/* The perturbation's modes and arrays (turbulence true); false with a message. */
static bool start_turbulence(ModelInstance *m, Plume *p) {
    double inner = m->r[R_turbulence_inner_scale], outer = m->r[R_turbulence_outer_scale];
    if (!(inner >= 4 * p->dx))
        FAIL("parameter turbulence_inner_scale = %g m must be >= 4*dx = %g m (the grid must resolve the smallest "
             "mode)", inner, 4 * p->dx);
    if (!(outer > inner))
        FAIL("parameter turbulence_outer_scale = %g m must exceed turbulence_inner_scale = %g m", outer, inner);
    Turbulence *tb = allocate(m, 1, sizeof(Turbulence));
    if (!tb) FAIL("out of memory for the turbulence");
    p->turb = tb;
    int n = m->i[I_turbulence_modes], nx = p->nx, ny = p->ny, threads = p->threads > 0 ? p->threads : 1;
    size_t count_x = (size_t)(nx + 1) * ny, count_y = (size_t)nx * (ny + 1);
    tb->n = n;
    tb->update = m->r[R_turbulence_update];
    tb->rows = (ny + PSI_ROWS) / PSI_ROWS * PSI_ROWS;
    tb->kx = allocate(m, (size_t)n * 5, sizeof(double));
    tb->cos_x = allocate(m, (size_t)n * 2 * (nx + 1), sizeof(double));
    tb->cos_y = allocate(m, (size_t)n * 2 * tb->rows, sizeof(double));
    tb->faces.nu_x = allocate(m, count_x, sizeof(double));
    tb->faces.nu_y = allocate(m, count_y, sizeof(double));
    tb->faces.sign_x = allocate(m, ny + 1, 1);
    tb->faces.sign_y = allocate(m, ny + 1, 1);
    tb->low_x = allocate(m, 2 * (size_t)(2 * ny + 1), sizeof(double));
    bool ok = tb->low_x && tb->kx && tb->cos_x && tb->cos_y && tb->faces.nu_x && tb->faces.nu_y && tb->faces.sign_x
              && tb->faces.sign_y;
    Ahead *a = &tb->ahead;
    bool ahead = threads > 1 && (double)nx * ny < THREADED_CELLS && (double)n * (nx + 1) * tb->rows >= AHEAD_MODE_CORNERS;
    Slice *slices[3] = {&tb->held_slice[0], &tb->held_slice[1], &a->slice};
    SliceWork *works[2] = {&tb->work, &a->work};
    for (int q = 0; q < (ahead ? 3 : 2); q++) {
        slices[q]->u = allocate(m, count_x, sizeof(double));
        slices[q]->v = allocate(m, count_y, sizeof(double));
        slices[q]->range = allocate(m, 2 * (size_t)(2 * ny + 1), sizeof(double));
        ok = ok && slices[q]->u && slices[q]->v && slices[q]->range;
    }
    for (int q = 0; q < (ahead ? 2 : 1); q++) { /* the thread ahead computes its slices alone */
        works[q]->psi = allocate(m, (size_t)(nx + 1) * (size_t)tb->rows, sizeof(double));
        works[q]->row_c = allocate(m, (size_t)n * 2 * PSI_ROWS * (q ? 1 : threads), sizeof(double));
        works[q]->time_c = allocate(m, (size_t)n * 2, sizeof(double));
        works[q]->block_max = allocate(m, 3 * (size_t)((ny + FACE_ROWS - 1) / FACE_ROWS), sizeof(double));
        ok = ok && works[q]->psi && works[q]->row_c && works[q]->time_c && works[q]->block_max;
    }
    if (!ok) FAIL("out of memory for the turbulence on a %d x %d grid", nx, ny);
    tb->sin_y = tb->cos_y + (size_t)n * tb->rows;
    tb->ky = tb->kx + n, tb->amp = tb->ky + n, tb->rate = tb->amp + n, tb->phase = tb->rate + n;
    tb->sin_x = tb->cos_x + (size_t)n * (nx + 1);
    tb->high_x = tb->low_x + ny, tb->low_y = tb->high_x + ny, tb->high_y = tb->low_y + ny + 1;
    if (!turbulence_modes(m, tb)) return false;
    for (int q = 0; q < n; q++)
        for (int i = 0; i <= nx; i++) {
            double x = m->r[R_x_min] + i * p->dx;
            tb->cos_x[(size_t)q * (nx + 1) + i] = cos(tb->kx[q] * x);
            tb->sin_x[(size_t)q * (nx + 1) + i] = sin(tb->kx[q] * x);
        }
    for (int q = 0; q < n; q++)
        for (int j = 0; j < tb->rows; j++) {
            double y = m->r[R_y_min] + j * p->dx;
            tb->cos_y[(size_t)q * tb->rows + j] = cos(tb->ky[q] * y);
            tb->sin_y[(size_t)q * tb->rows + j] = sin(tb->ky[q] * y);
        }
    if (ahead) { /* without the thread (it cannot start): every slice computed in the step */
        a->k = LONG_MIN, a->p = p, a->pid = getpid();
        if (!pthread_mutex_init(&a->lock, NULL)) {
            if (!pthread_cond_init(&a->wake, NULL)) {
                if (!pthread_cond_init(&a->done, NULL)) {
                    a->running = !pthread_create(&a->thread, NULL, ahead_thread, tb);
                    if (!a->running) pthread_cond_destroy(&a->done);
                }
                if (!a->running) pthread_cond_destroy(&a->wake);
            }
            if (!a->running) pthread_mutex_destroy(&a->lock);
        }
    }
    return true;
}

static void free_turbulence(ModelInstance *m, Turbulence *tb) {
    if (!tb) return;
    Ahead *a = &tb->ahead;
    if (a->running && a->pid == getpid()) { /* the thread ends (after the slice under way) before its arrays go */
        pthread_mutex_lock(&a->lock);
        a->quit = true;
        pthread_cond_signal(&a->wake);
        pthread_mutex_unlock(&a->lock);
        pthread_join(a->thread, NULL);
        pthread_cond_destroy(&a->done);
        pthread_cond_destroy(&a->wake);
        pthread_mutex_destroy(&a->lock);
    }
    Slice *h = tb->held_slice;
    SliceWork *w = &tb->work, *aw = &a->work;
    void *arrays[] = {tb->kx, tb->cos_x, tb->cos_y, tb->faces.nu_x, tb->faces.nu_y, tb->faces.sign_x,
                      tb->faces.sign_y, tb->low_x, h[0].u, h[0].v, h[0].range, h[1].u, h[1].v, h[1].range,
                      a->slice.u, a->slice.v, a->slice.range, w->psi, w->row_c, w->time_c, w->block_max,
                      aw->psi, aw->row_c, aw->time_c, aw->block_max};
    for (size_t q = 0; q < sizeof arrays / sizeof arrays[0]; q++)
        if (arrays[q]) m->callbacks.freeMemory(arrays[q]);
    m->callbacks.freeMemory(tb);
}

static void keep_openmp_loaded(void) { (void)dlopen("libgomp.so.1", RTLD_LAZY | RTLD_NOLOAD); }

ModelStatus model_initialize(ModelInstance *m) {
    int nx, ny;
    CurrentField *field = NULL;
    const char *current_file = m->s[S_current_file];
    bool loaded = !(current_file && current_file[0]) || load_field(m, &field);
    if (!loaded || !check_parameters(m, field, &nx, &ny)) {
        free_field(m, field);
        return MODEL_ERROR;
    }
    if (m->i[I_scheme] == SCHEME_ADI && m->i[I_threads] > 1) keep_openmp_loaded();
    Plume *p = allocate(m, 1, sizeof(Plume));
    if (!p) {
        free_field(m, field);
        model_log(m, MODEL_ERROR, "out of memory");
        return MODEL_ERROR;
    }
    m->data = p;
    p->field = field;
    if (field && !allocate_faces(m, field, nx, ny, m->r[R_dx])) {
        model_log(m, MODEL_ERROR, "out of memory for the current_file's faces on a %d x %d grid", nx, ny);
        return MODEL_ERROR;
    }
    p->nx = nx;
    p->ny = ny;
    p->stride = nx + 2 * NG;
    p->dx = m->r[R_dx];
    p->xc0 = m->r[R_x_min] + 0.5 * p->dx;
    p->yc0 = m->r[R_y_min] + 0.5 * p->dx;
    size_t cells = (size_t)p->stride * (size_t)(ny + 2 * NG);
    p->c = allocate(m, cells, sizeof(double));
    p->w = allocate(m, cells, sizeof(double));
    p->flux = allocate(m, 2 * (size_t)(nx + ny + 2), sizeof(double));
    bool adi = m->i[I_scheme] == SCHEME_ADI;
    p->threads = m->i[I_threads];
    p->z = adi ? allocate(m, cells, sizeof(double)) : NULL;
    p->lines = adi ? allocate(m, 3 * (size_t)(nx + ny), sizeof(double)) : NULL;
    p->scratch = adi ? allocate(m, (size_t)(nx > ny ? nx : ny), sizeof(double)) : NULL;
    p->thread_flux_size = (size_t)(nx + 1 > 2 * ADVECT_COLUMNS ? nx + 1 : 2 * ADVECT_COLUMNS);
    p->advect_width = advect_width(nx);
    p->thread_flux = adi ? allocate(m, p->thread_flux_size * (size_t)p->threads, sizeof(double)) : NULL;
    p->block_out = adi ? allocate(m, (size_t)(ny / ADVECT_ROWS + nx / ADVECT_COLUMNS + 2), sizeof(double)) : NULL;
    double side = 2 * ceil(3 * m->r[R_vessel_mixing_radius] / p->dx) + 3, longest = nx > ny ? nx : ny;
    p->window = m->b[B_vessel_mixing] ? (int)(side < longest ? side : longest) : 1; /* at most the grid */
    size_t window_cells = (size_t)p->window * (size_t)p->window;
    p->mix_old = allocate(m, window_cells, sizeof(double));
    p->mix_east = allocate(m, window_cells, sizeof(double));
    p->mix_north = allocate(m, window_cells, sizeof(double));
    p->flags = allocate(m, 2 * (size_t)(nx + 8), sizeof(unsigned char));
    if (p->flags) memset(p->flags, 0, 2 * (size_t)(nx + 8));
    p->contour_stale = true;
    if (!p->c || !p->w || !p->flux || !p->mix_old || !p->mix_east || !p->mix_north || !p->flags
        || (adi && (!p->z || !p->lines || !p->scratch || !p->thread_flux || !p->block_out))) {
        model_log(m, MODEL_ERROR, "out of memory for a %d x %d grid", nx, ny);
        return MODEL_ERROR;
    }
    m->i[I_nx] = nx;
    m->i[I_ny] = ny;
    const char *land_file = m->s[S_land_file];
    if (land_file && land_file[0]) {
        if (!load_land(m, p)) return MODEL_ERROR;
        if (!p->scratch) p->scratch = allocate(m, (size_t)(nx > ny ? nx : ny), sizeof(double));
        if (!p->scratch) {
            model_log(m, MODEL_ERROR, "out of memory for a %d x %d grid", nx, ny);
            return MODEL_ERROR;
        }
    }
    if (m->b[B_turbulence] && !start_turbulence(m, p)) return MODEL_ERROR;
    if (m->b[B_wash]) {
        p->wash_reach = wash_reach_cells(p->dx);
        size_t side = 2 * (size_t)p->wash_reach + 1;
        p->parcels = allocate(m, (size_t)m->i[I_wash_parcels], sizeof(WashParcel));
        p->wash_weight = allocate(m, side * side, sizeof(double));
        if (!p->parcels || !p->wash_weight) {
            model_log(m, MODEL_ERROR, "out of memory for %d wash parcels", m->i[I_wash_parcels]);
            return MODEL_ERROR;
        }
    }
    p->spinning = m->r[R_spinup_time] > 0;
    if (p->spinning)
        advance_begin(m, p, m->start_time - m->r[R_spinup_time], m->r[R_spinup_time], true, false, &p->spinup);
    return MODEL_OK;
}

/* The spin-up in slices of about `budget` cell updates, then the puff, the masses and the snapshot file. */
ModelStatus model_initialize_slice(ModelInstance *m, double budget, double *fraction) {
    Plume *p = m->data;
    *fraction = 1;
    if (p->ready) return MODEL_OK;
    if (p->spinning) {
        Tally tally = {0, 0, 0};
        for (;;) { /* turbulence: piece after piece (a finite budget: one a call at most) */
            bool done = advance_run(m, p, &p->spinup, budget, &tally);
            if (done && !advance_more(m, p, &p->spinup)) break;
            if (done && budget == INFINITY) continue;
            double spin = m->r[R_spinup_time], begun = p->spinup.t - (m->start_time - spin);
            *fraction = p->turb ? (begun + (done ? 0 : advance_fraction(&p->spinup)) * p->spinup.h) / spin
                                : advance_fraction(&p->spinup);
            return MODEL_OK;
        }
        p->spinning = false;
    }
    p->ready = true;
    double puff = m->r[R_puff_mass];
    if (puff > 0) {
        double s2 = m->r[R_puff_width] * m->r[R_puff_width], peak = puff / (2 * M_PI * s2);
        for (int j = 0; j < p->ny; j++) {
            double y = p->yc0 + j * p->dx - m->r[R_puff_y];
            for (int i = 0; i < p->nx; i++) {
                double x = p->xc0 + i * p->dx - m->r[R_puff_x];
                p->c[AT(p, i, j)] += peak * exp(-(x * x + y * y) / (2 * s2));
            }
        }
        if (p->land) /* the puff lies on the water only */
            for (int j = 0; j < p->ny; j++)
                for (int i = 0; i < p->nx; i++)
                    if (LAND(p, i, j)) p->c[AT(p, i, j)] = 0;
    }
    m->r[R_mass_out] = 0;
    m->r[R_mass_released] = 0;
    m->r[R_mass_mixed_down] = 0;
    m->i[I_substeps] = 0;
    m->r[R_total_mass] = field_mass(p);
    p->next_frame = 1;
    p->next_period = 0;
    p->contour_stale = true;
    if (m->s[S_snapshot_file] && m->s[S_snapshot_file][0] && !open_snapshots(m, p)) return MODEL_ERROR;
    return MODEL_OK;
}

ModelStatus model_step(ModelInstance *m, double t, double h) {
    Plume *p = m->data;
    if (p->snapshot_failed) return MODEL_ERROR; /* open_snapshots logged why */
    if (m->b[B_vessel_mixing] || m->b[B_wash]) {
        double inputs[6] = {m->r[R_usv_x], m->r[R_usv_y], m->r[R_usv_thrust], m->r[R_usv_psi],
                            m->r[R_usv_thrust_port], m->r[R_usv_thrust_stbd]};
        const char *names[6] = {"usv_x", "usv_y", "usv_thrust", "usv_psi", "usv_thrust_port", "usv_thrust_stbd"};
        for (int n = 0; n < (m->b[B_wash] ? 6 : 3); n++) {
            if (!isfinite(inputs[n])) {
                model_log(m, MODEL_ERROR, "input %s = %g at t = %g s must be finite", names[n], inputs[n], t);
                return MODEL_ERROR;
            }
        }
    }
    if (p->land && m->b[B_land_stop]) { /* grounding ends the run (readme.md, "Land") */
        int count, first = first_on_land(m, p, &count);
        if (first >= 0) {
            char what[32];
            point_name(first, what, sizeof what);
            double x = first < 4 ? m->r[R_query_x + first] : m->r[R_usv_x];
            double y = first < 4 ? m->r[R_query_y + first] : m->r[R_usv_y];
            model_log(m, MODEL_WARNING, "grounded at t = %g s: %s at (%g, %g) m is on land (land_file); the run "
                      "ends here (land_stop)", t, what, x, y);
            m->time = t;
            m->terminated = true;
            return MODEL_DISCARD;
        }
    }
    Tally tally = {0, 0, 0};
    Advance plan;
    double period = m->r[R_transport_period];
    if (period > 0 && h > MAX_PERIODS_A_STEP * period) {
        model_log(m, MODEL_ERROR, "parameter transport_period = %g s is too short for the step of %g s; expected 0 "
                  "(every step) or at least the step / %d", period, h, MAX_PERIODS_A_STEP);
        return MODEL_ERROR;
    }
    if (period > 0) {
        /* the prop-wash over the step, Strang-wise around the transport periods whose middle it reaches */
        bool mixing = m->b[B_vessel_mixing] && prepare_mixing(p, m, 0.5 * h);
        if (mixing) vessel_mixing(p);
        bool transported = false;
        while ((t + h - m->start_time) / period + 1e-9 >= (double)p->next_period + 0.5) {
            advance_begin(m, p, m->start_time + (double)p->next_period * period, period, false, false, &plan);
            advance_run(m, p, &plan, INFINITY, &tally);
            while (advance_more(m, p, &plan)) advance_run(m, p, &plan, INFINITY, &tally);
            p->next_period++;
            transported = true;
        }
        if (mixing) vessel_mixing(p);
        if (transported || mixing) field_changed(p, !transported);
    } else {
        advance_begin(m, p, t, h, false, true, &plan);
        advance_run(m, p, &plan, INFINITY, &tally);
        while (advance_more(m, p, &plan)) advance_run(m, p, &plan, INFINITY, &tally);
        field_changed(p, false);
    }
    int box[4];
    if (p->parcels && wash_step(m, p, t, h, box)) region_changed(p, box[0], box[1], box[2], box[3]);
    m->r[R_mass_out] += tally.mass_out;
    m->r[R_mass_released] += tally.mass_released;
    m->i[I_substeps] += tally.substeps;
    m->r[R_total_mass] = field_mass(p);
    if (!isfinite(m->r[R_total_mass])) {
        model_log(m, MODEL_ERROR, "the concentration field is not finite at t = %g s", t + h);
        return MODEL_ERROR;
    }
    double interval = m->r[R_snapshot_interval], frames = (t + h - m->start_time) / interval + 1e-9;
    if (p->snapshot && frames >= (double)p->next_frame) {
        if (!write_frame(p, t + h)) {
            model_log(m, MODEL_ERROR, "snapshot_file '%s': write failed at t = %g s (%s)", m->s[S_snapshot_file], t + h,
                      strerror(errno));
            return MODEL_ERROR;
        }
        p->next_frame = (long)floor(frames) + 1;
    }
    return MODEL_OK;
}

/* The cell (i, j) at or below (x, y) among the centres and the weights beyond it: bilinear between cell
 * centres, constant within dx/2 of an edge; false outside the domain. */
static bool locate_sample(const ModelInstance *m, const Plume *p, double x, double y, int *i, int *j, double *wx,
                          double *wy) {
    if (!inside(m, x, y)) return false;
    double fx = (x - p->xc0) / p->dx, fy = (y - p->yc0) / p->dx;
    fx = fx < 0 ? 0 : (fx > p->nx - 1 ? p->nx - 1 : fx);
    fy = fy < 0 ? 0 : (fy > p->ny - 1 ? p->ny - 1 : fy);
    *i = (int)fx, *j = (int)fy;
    if (*i > p->nx - 2) *i = p->nx - 2;
    if (*j > p->ny - 2) *j = p->ny - 2;
    *wx = fx - *i, *wy = fy - *j;
    return true;
}

/* sample() with land: 0 in a land cell; else the bilinear weights of the water corners only, rescaled to sum
 * to 1 (a land corner holds 0, which is no value of the water). */
static double sample_land(const ModelInstance *m, const Plume *p, double x, double y, int i, int j, double wx,
                          double wy) {
    if (on_land(m, p, x, y)) return 0;
    double weight[4] = {(1 - wx) * (1 - wy), wx * (1 - wy), (1 - wx) * wy, wx * wy}, sum = 0, value = 0;
    int di[4] = {0, 1, 0, 1}, dj[4] = {0, 0, 1, 1};
    for (int q = 0; q < 4; q++) {
        if (LAND(p, i + di[q], j + dj[q])) continue;
        sum += weight[q];
        value += weight[q] * p->c[AT(p, i + di[q], j + dj[q])];
    }
    return sum > 0 ? value / sum : 0;
}

/* Bilinear interpolation between cell centres; constant within dx/2 of an edge, 0 outside. */
static double sample(const ModelInstance *m, const Plume *p, double x, double y) {
    if (!isfinite(x) || !isfinite(y)) return NAN;
    int i, j;
    double wx, wy;
    if (!locate_sample(m, p, x, y, &i, &j, &wx, &wy)) return 0;
    size_t k = AT(p, i, j), s = (size_t)p->stride;
    if (p->land) return sample_land(m, p, x, y, i, j, wx, wy);
    return (1 - wy) * ((1 - wx) * p->c[k] + wx * p->c[k + 1]) + wy * ((1 - wx) * p->c[k + s] + wx * p->c[k + s + 1]);
}

/* dc/dx (axis 0) or dc/dy (axis 1) at the centre of cell (i, j): central differences, one-sided at the
 * grid's edges (numpy.gradient's, so the same as plumecosim.mission.metrics.Field.gradient). */
static double centre_gradient(const Plume *p, int axis, int i, int j) {
    int n = axis == 0 ? p->nx : p->ny, q = axis == 0 ? i : j;
    ptrdiff_t s = axis == 0 ? 1 : p->stride;
    const double *c = p->c + AT(p, i, j);
    if (p->land) { /* differences across water only: one-sided beside land, 0 on land or between two */
        int di = axis == 0, dj = axis == 1;
        if (LAND(p, i, j)) return 0;
        bool low = q > 0 && !LAND(p, i - di, j - dj), high = q < n - 1 && !LAND(p, i + di, j + dj);
        if (low && high) return (c[s] - c[-s]) / (2 * p->dx);
        if (high) return (c[s] - c[0]) / p->dx;
        if (low) return (c[0] - c[-s]) / p->dx;
        return 0;
    }
    if (q == 0) return (c[s] - c[0]) / p->dx;
    if (q == n - 1) return (c[0] - c[-s]) / p->dx;
    return (c[s] - c[-s]) / (2 * p->dx);
}

/* The gradient at (x, y): the centres' gradients interpolated bilinearly as sample() does (0 outside). */
static void sample_gradient(const ModelInstance *m, const Plume *p, double x, double y, double *gx, double *gy) {
    int i, j;
    double wx, wy;
    if (!isfinite(x) || !isfinite(y)) {
        *gx = *gy = NAN;
        return;
    }
    if (!locate_sample(m, p, x, y, &i, &j, &wx, &wy) || on_land(m, p, x, y)) {
        *gx = *gy = 0;
        return;
    }
    double g[2];
    for (int axis = 0; axis < 2; axis++)
        g[axis] = (1 - wy) * ((1 - wx) * centre_gradient(p, axis, i, j) + wx * centre_gradient(p, axis, i + 1, j))
                  + wy * ((1 - wx) * centre_gradient(p, axis, i, j + 1) + wx * centre_gradient(p, axis, i + 1, j + 1));
    *gx = g[0];
    *gy = g[1];
}

/* ----------------------------------------------------------------------- level contour ---- */

/* The `level` contour by marching squares on the squares between cell centres: in each square whose
 * corners are not all on one side (c >= level is inside), a segment between the crossings of its edges
 * (linear interpolation along each edge); a saddle (two opposite corners inside) is split by the mean
 * of the four corners. Rebuilt whenever the field changes: the whole grid after a transport advance,
 * only the squares of the prop-wash window after a step that changed nothing else. */

static bool add_segment(ModelInstance *m, Plume *p, const Segment *segment) {
    if (p->n_segments == p->segment_capacity) {
        int capacity = p->segment_capacity ? 2 * p->segment_capacity : 1024;
        Segment *grown = allocate(m, (size_t)capacity, sizeof(Segment));
        if (!grown) return false;
        if (p->segments) memcpy(grown, p->segments, sizeof(Segment) * (size_t)p->n_segments);
        m->callbacks.freeMemory(p->segments);
        p->segments = grown;
        p->segment_capacity = capacity;
    }
    p->segments[p->n_segments++] = *segment;
    return true;
}

/* The segments of square (i, j) (corners SW, SE, NE, NW = 0..3; edge e from corner e to e + 1 mod 4). */
static bool square_segments(ModelInstance *m, Plume *p, double level, int i, int j) {
    size_t k = AT(p, i, j), s = (size_t)p->stride;
    if (p->land && (LAND(p, i, j) || LAND(p, i + 1, j) || LAND(p, i, j + 1) || LAND(p, i + 1, j + 1)))
        return true; /* the curve ends at the shore: no segment in a square with a land corner */
    double v[4] = {p->c[k], p->c[k + 1], p->c[k + s + 1], p->c[k + s]};
    double cx[4] = {0, 1, 1, 0}, cy[4] = {0, 0, 1, 1};
    bool in[4];
    for (int q = 0; q < 4; q++) in[q] = v[q] >= level;
    double px[4], py[4]; /* the crossing on edge e */
    int crossings = 0;
    for (int e = 0; e < 4; e++) {
        int a = e, b = (e + 1) % 4;
        if (in[a] == in[b]) continue;
        double t = (level - v[a]) / (v[b] - v[a]);
        px[e] = p->xc0 + (i + cx[a] + t * (cx[b] - cx[a])) * p->dx;
        py[e] = p->yc0 + (j + cy[a] + t * (cy[b] - cy[a])) * p->dx;
        crossings++;
    }
    int pairs[2][2], n = 0;
    if (crossings == 2) {
        int first = -1;
        for (int e = 0; e < 4; e++) {
            if (in[e] == in[(e + 1) % 4]) continue;
            if (first < 0) first = e;
            else pairs[n][0] = first, pairs[n][1] = e, n++;
        }
    } else if (crossings == 4) {
        /* cut off the two corners on the other side than the centre's mean value */
        bool centre = 0.25 * (v[0] + v[1] + v[2] + v[3]) >= level;
        for (int q = 0; q < 4; q++)
            if (in[q] != centre) pairs[n][0] = (q + 3) % 4, pairs[n][1] = q, n++;
    }
    for (int q = 0; q < n; q++) {
        Segment segment = {px[pairs[q][0]], py[pairs[q][0]], px[pairs[q][1]], py[pairs[q][1]], i, j};
        if (!add_segment(m, p, &segment)) return false;
    }
    return true;
}

/* Flags c >= level of row j into f (bytes 0/1; the 8 bytes after the row 0). */
static void row_flags(const Plume *p, double level, int j, unsigned char *f) {
    const double *c = p->c + AT(p, 0, j);
    for (int i = 0; i < p->nx; i++) f[i] = c[i] >= level;
}

/* Every square of the grid: rows of flags, eight squares at a time skipped when none is crossed. */
static bool contour_all(ModelInstance *m, Plume *p, double level) {
    int nx = p->nx, stride = nx + 8;
    unsigned char *rows[2] = {p->flags, p->flags + stride};
    p->n_segments = 0;
    row_flags(p, level, 0, rows[0]);
    for (int j = 0; j < p->ny - 1; j++) {
        unsigned char *low = rows[j % 2], *high = rows[(j + 1) % 2];
        row_flags(p, level, j + 1, high);
        for (int i = 0; i < nx - 1; i += 8) {
            uint64_t l0, l1, h0, h1;
            memcpy(&l0, low + i, 8), memcpy(&l1, low + i + 1, 8);
            memcpy(&h0, high + i, 8), memcpy(&h1, high + i + 1, 8);
            uint64_t crossed = (l0 | l1 | h0 | h1) & ~(l0 & l1 & h0 & h1);
            if (!crossed) continue;
            for (int q = 0; q < 8 && i + q < nx - 1; q++)
                if ((crossed >> (8 * q)) & 1 && !square_segments(m, p, level, i + q, j)) return false;
        }
    }
    return true;
}

/* The squares (i0..i1) x (j0..j1) again: their old segments dropped, new ones traced. */
static bool contour_squares(ModelInstance *m, Plume *p, double level, int i0, int j0, int i1, int j1) {
    int kept = 0;
    for (int q = 0; q < p->n_segments; q++) {
        const Segment *s = &p->segments[q];
        if (s->i >= i0 && s->i <= i1 && s->j >= j0 && s->j <= j1) continue;
        p->segments[kept++] = *s;
    }
    p->n_segments = kept;
    for (int j = j0; j <= j1; j++)
        for (int i = i0; i <= i1; i++)
            if (!square_segments(m, p, level, i, j)) return false;
    return true;
}

/* The field changed: everywhere, or (window) only on the prop-wash window's cells. */
static void field_changed(Plume *p, bool window) {
    if (!window) {
        p->contour_stale = true;
        return;
    }
    region_changed(p, p->mix_i0, p->mix_j0, p->mix_i0 + p->mix_nw - 1, p->mix_j0 + p->mix_mw - 1);
}

/* The field changed only on the cells [i0, i1] x [j0, j1]: the squares with one of them as a corner. */
static void region_changed(Plume *p, int i0, int j0, int i1, int j1) {
    if (p->contour_stale) return;
    i0 -= 1, j0 -= 1;
    i0 = i0 < 0 ? 0 : i0, j0 = j0 < 0 ? 0 : j0;
    i1 = i1 > p->nx - 2 ? p->nx - 2 : i1, j1 = j1 > p->ny - 2 ? p->ny - 2 : j1;
    if (p->window_stale) { /* a step without outputs in between: both windows */
        i0 = i0 < p->stale_i0 ? i0 : p->stale_i0, j0 = j0 < p->stale_j0 ? j0 : p->stale_j0;
        i1 = i1 > p->stale_i1 ? i1 : p->stale_i1, j1 = j1 > p->stale_j1 ? j1 : p->stale_j1;
    }
    p->window_stale = true;
    p->stale_i0 = i0, p->stale_j0 = j0, p->stale_i1 = i1, p->stale_j1 = j1;
}

/* Shortest distance from (x, y) to the contour's segments (INFINITY without any). */
static double contour_distance(const Plume *p, double x, double y) {
    double best = INFINITY;
    for (int q = 0; q < p->n_segments; q++) {
        const Segment *s = &p->segments[q];
        double ax = s->x1 - s->x0, ay = s->y1 - s->y0, wx = x - s->x0, wy = y - s->y0;
        double length2 = ax * ax + ay * ay, t = length2 > 0 ? (wx * ax + wy * ay) / length2 : 0;
        t = t < 0 ? 0 : (t > 1 ? 1 : t);
        double dx = wx - t * ax, dy = wy - t * ay, d2 = dx * dx + dy * dy;
        best = d2 < best ? d2 : best;
    }
    return sqrt(best);
}

/* level_distance, level_found: the signed distance of the vessel to the level contour (see readme.md). */
static void update_level(ModelInstance *m, Plume *p) {
    double level = m->r[R_level], x = m->r[R_usv_x], y = m->r[R_usv_y];
    m->r[R_level_distance] = 0;
    m->b[B_level_found] = false;
    if (!(level > 0) || !p->ready) return;
    if (p->contour_stale) {
        if (!contour_all(m, p, level)) p->n_segments = 0;
        p->contour_stale = p->window_stale = false;
    } else if (p->window_stale) {
        if (!contour_squares(m, p, level, p->stale_i0, p->stale_j0, p->stale_i1, p->stale_j1)) p->contour_stale = true;
        p->window_stale = false;
    }
    double side = m->r[R_c_vessel] < level ? 1 : -1;
    if (!isfinite(x) || !isfinite(y)) {
        m->r[R_level_distance] = NAN;
        return;
    }
    if (p->n_segments == 0) {
        m->r[R_level_distance] = side * hypot(m->r[R_x_max] - m->r[R_x_min], m->r[R_y_max] - m->r[R_y_min]);
        return;
    }
    m->b[B_level_found] = true;
    m->r[R_level_distance] = side * contour_distance(p, x, y);
}

/* outside_domain: how many of the five sampled points (the query points, the vessel) lie outside the
 * domain, where c, c_vessel and the gradient read 0; the first time one does, a warning names it. */
static void update_outside(ModelInstance *m, Plume *p) {
    int outside = 0, first = -1;
    for (int n = 0; n < 5; n++) {
        double x = n < 4 ? m->r[R_query_x + n] : m->r[R_usv_x], y = n < 4 ? m->r[R_query_y + n] : m->r[R_usv_y];
        if (isfinite(x) && isfinite(y) && !inside(m, x, y)) {
            outside++;
            if (first < 0) first = n;
        }
    }
    m->i[I_outside_domain] = outside;
    if (outside > 0 && !p->warned_outside) {
        p->warned_outside = true;
        double x = first < 4 ? m->r[R_query_x + first] : m->r[R_usv_x];
        double y = first < 4 ? m->r[R_query_y + first] : m->r[R_usv_y];
        char what[32];
        if (first < 4) snprintf(what, sizeof what, "query point %d", first + 1);
        else snprintf(what, sizeof what, "the vessel");
        model_log(m, MODEL_WARNING, "t = %g s: %s at (%g, %g) m is outside the domain [%g, %g] x [%g, %g] m; "
                  "the concentration reads 0 there (outside_domain counts the points outside; warned once)",
                  m->time, what, x, y, m->r[R_x_min], m->r[R_x_max], m->r[R_y_min], m->r[R_y_max]);
    }
}

/* The first of the five sampled points (the query points, the vessel: 4) on land, -1 if none; *count how many. */
static int first_on_land(const ModelInstance *m, const Plume *p, int *count) {
    int first = -1;
    *count = 0;
    for (int n = 0; n < 5; n++) {
        double x = n < 4 ? m->r[R_query_x + n] : m->r[R_usv_x], y = n < 4 ? m->r[R_query_y + n] : m->r[R_usv_y];
        if (on_land(m, p, x, y)) {
            (*count)++;
            if (first < 0) first = n;
        }
    }
    return first;
}

/* The words for sampled point n (0-3 the query points, 4 the vessel). */
static void point_name(int n, char *what, size_t size) {
    if (n < 4) snprintf(what, size, "query point %d", n + 1);
    else snprintf(what, size, "the vessel");
}

/* on_land: how many of the five sampled points lie on land, where c, c_vessel, the gradient and the current read
 * 0; the first time one does, a warning names it. */
static void update_land(ModelInstance *m, Plume *p) {
    int count, first = first_on_land(m, p, &count);
    m->i[I_on_land] = count;
    if (on_land(m, p, m->r[R_usv_x], m->r[R_usv_y])) m->r[R_current_u] = m->r[R_current_v] = 0;
    if (count > 0 && !p->warned_land) {
        p->warned_land = true;
        char what[32];
        point_name(first, what, sizeof what);
        double x = first < 4 ? m->r[R_query_x + first] : m->r[R_usv_x];
        double y = first < 4 ? m->r[R_query_y + first] : m->r[R_usv_y];
        model_log(m, MODEL_WARNING, "t = %g s: %s at (%g, %g) m is on land (land_file); the concentration reads 0 "
                  "there (on_land counts the points on land; warned once)", m->time, what, x, y);
    }
}

void model_update_outputs(ModelInstance *m) {
    Plume *p = m->data;
    if (!p) return;
    for (int n = 0; n < 4; n++) m->r[R_c + n] = sample(m, p, m->r[R_query_x + n], m->r[R_query_y + n]);
    update_outside(m, p);
    current_at_point(m, p->field, m->r[R_usv_x], m->r[R_usv_y], m->time, &m->r[R_current_u], &m->r[R_current_v]);
    if (p->turb) {
        double u, v;
        turbulence_at(p->turb, m->r[R_usv_x], m->r[R_usv_y], m->time, &u, &v);
        m->r[R_current_u] += u, m->r[R_current_v] += v;
    }
    if (p->land) update_land(m, p);
    m->r[R_c_vessel] = sample(m, p, m->r[R_usv_x], m->r[R_usv_y]);
    sample_gradient(m, p, m->r[R_usv_x], m->r[R_usv_y], &m->r[R_grad_x_vessel], &m->r[R_grad_y_vessel]);
    update_level(m, p);
}

void model_free(ModelInstance *m) {
    Plume *p = m->data;
    if (!p) return;
    if (p->snapshot) fclose(p->snapshot);
    m->callbacks.freeMemory(p->c);
    m->callbacks.freeMemory(p->w);
    m->callbacks.freeMemory(p->flux);
    m->callbacks.freeMemory(p->z);
    m->callbacks.freeMemory(p->lines);
    m->callbacks.freeMemory(p->scratch);
    m->callbacks.freeMemory(p->thread_flux);
    m->callbacks.freeMemory(p->block_out);
    m->callbacks.freeMemory(p->mix_old);
    m->callbacks.freeMemory(p->mix_east);
    m->callbacks.freeMemory(p->mix_north);
    m->callbacks.freeMemory(p->segments);
    m->callbacks.freeMemory(p->flags);
    m->callbacks.freeMemory(p->land);
    m->callbacks.freeMemory(p->open_x);
    m->callbacks.freeMemory(p->open_y);
    m->callbacks.freeMemory(p->line_work);
    free_field(m, p->field);
    free_turbulence(m, p->turb);
    m->callbacks.freeMemory(p->parcels);
    m->callbacks.freeMemory(p->wash_weight);
    m->callbacks.freeMemory(p);
    m->data = NULL;
}

/* The FMU state is the padded field, the snapshot counter (the snapshot file is not rewound), whether
 * the initial field is complete and the next transport period. Restoring a complete one into an instance still initializing completes
 * its initialization without the spin-up: the snapshot file (if any) opens with the restored field as its
 * first frame, as it would have after the spin-up (a failure to open it fails the next step). */
static size_t field_bytes(const Plume *p) { return (size_t)p->stride * (size_t)(p->ny + 2 * NG) * sizeof(double); }

static size_t parcel_bytes(const ModelInstance *m) {
    const Plume *p = m->data;
    return p->parcels ? (size_t)m->i[I_wash_parcels] * sizeof(WashParcel) + 2 * sizeof(int) + sizeof(double) : 0;
}

size_t model_state_size(const ModelInstance *m) {
    return field_bytes(m->data) + 2 * sizeof(long) + sizeof(int) + parcel_bytes(m);
}

void model_state_save(const ModelInstance *m, void *buffer) {
    const Plume *p = m->data;
    int ready = p->ready;
    memcpy(buffer, p->c, field_bytes(p));
    memcpy((char *)buffer + field_bytes(p), &p->next_frame, sizeof(long));
    memcpy((char *)buffer + field_bytes(p) + sizeof(long), &ready, sizeof(int));
    memcpy((char *)buffer + field_bytes(p) + sizeof(long) + sizeof(int), &p->next_period, sizeof(long));
    if (p->parcels) { /* the wash: its parcels, ring and clock */
        char *at = (char *)buffer + field_bytes(p) + 2 * sizeof(long) + sizeof(int);
        memcpy(at, p->parcels, (size_t)m->i[I_wash_parcels] * sizeof(WashParcel));
        at += (size_t)m->i[I_wash_parcels] * sizeof(WashParcel);
        memcpy(at, &p->parcel_head, sizeof(int));
        memcpy(at + sizeof(int), &p->parcel_count, sizeof(int));
        memcpy(at + 2 * sizeof(int), &p->wash_clock, sizeof(double));
    }
}

void model_state_restore(ModelInstance *m, const void *buffer) {
    Plume *p = m->data;
    int ready;
    memcpy(p->c, buffer, field_bytes(p));
    memcpy(&p->next_frame, (const char *)buffer + field_bytes(p), sizeof(long));
    memcpy(&ready, (const char *)buffer + field_bytes(p) + sizeof(long), sizeof(int));
    memcpy(&p->next_period, (const char *)buffer + field_bytes(p) + sizeof(long) + sizeof(int), sizeof(long));
    if (p->parcels) {
        const char *at = (const char *)buffer + field_bytes(p) + 2 * sizeof(long) + sizeof(int);
        memcpy(p->parcels, at, (size_t)m->i[I_wash_parcels] * sizeof(WashParcel));
        at += (size_t)m->i[I_wash_parcels] * sizeof(WashParcel);
        memcpy(&p->parcel_head, at, sizeof(int));
        memcpy(&p->parcel_count, at + sizeof(int), sizeof(int));
        memcpy(&p->wash_clock, at + 2 * sizeof(int), sizeof(double));
    }
    p->contour_stale = true;
    if (ready && !p->ready) {
        p->ready = true;
        p->spinning = false;
        const char *path = m->s[S_snapshot_file];
        if (path && path[0] && !p->snapshot && !open_snapshots(m, p)) p->snapshot_failed = true;
    }
}
