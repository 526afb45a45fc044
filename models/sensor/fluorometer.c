/* Fluorometer instrument chain; equations documented in fluorometer.h and readme.md. */
#include <math.h>
#include "fluorometer.h"

int fluor_gain_valid(int gain) { return gain == 1 || gain == 10 || gain == 100; }

double fluor_scale(int gain) {
    return fluor_gain_valid(gain) ? FLUOR_FULL_SCALE_X1 / (gain * FLUOR_V_MAX) : 0.0;
}

double fluor_concentration_to_voltage(double c, int gain, double blank_voltage, int *saturated) {
    if (!fluor_gain_valid(gain)) return NAN;
    double v = blank_voltage + c / fluor_scale(gain);
    if (saturated) *saturated = v >= FLUOR_V_MAX;
    return v < 0.0 ? 0.0 : v > FLUOR_V_MAX ? FLUOR_V_MAX : v;
}

double fluor_voltage_to_concentration(double v, int gain, double blank_voltage, double scale_error,
                                      double offset_error) {
    if (!fluor_gain_valid(gain)) return NAN;
    return fluor_scale(gain) * (1.0 + scale_error) * (v - blank_voltage) + offset_error;
}

double fluor_adc_lsb(int bits, double range) { return range / ldexp(1.0, bits - 1); }

int32_t fluor_adc_code(double v, int bits, double range, int *clipped) {
    double top = ldexp(1.0, bits - 1);
    double code = nearbyint(v / fluor_adc_lsb(bits, range));
    int clip = 0;
    if (!(code < top)) { /* also catches NaN */
        code = top - 1.0;
        clip = 1;
    } else if (code < -top) {
        code = -top;
        clip = 1;
    }
    if (clipped) *clipped = clip;
    return (int32_t)code;
}

double fluor_code_to_voltage(int32_t code, int bits, double range) {
    return code * fluor_adc_lsb(bits, range);
}

double fluor_clamp_detection_limit(double c, double detection_limit) {
    return c < detection_limit ? detection_limit : c;
}

static uint64_t splitmix64(uint64_t x) {
    x += 0x9E3779B97F4A7C15ULL;
    x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ULL;
    x = (x ^ (x >> 27)) * 0x94D049BB133111EBULL;
    return x ^ (x >> 31);
}

double fluor_normal(uint64_t seed, uint32_t stream, uint64_t index) {
    uint64_t key = splitmix64(splitmix64(splitmix64(seed) ^ stream) ^ index);
    uint64_t a = splitmix64(key), b = splitmix64(key ^ 0xD1B54A32D192ED03ULL);
    double u1 = ((a >> 11) + 1) * 0x1.0p-53; /* (0, 1] so log(u1) is finite */
    double u2 = (b >> 11) * 0x1.0p-53;       /* [0, 1) */
    return sqrt(-2.0 * log(u1)) * cos(6.283185307179586 * u2);
}
