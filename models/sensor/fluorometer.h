/* Fluorometer instrument chain (Turner Designs Cyclops-7, Rhodamine), FMI-free.
 *
 * One source of the instrument equations: the Sensor FMU (sensor.c) and the Python module
 * plumecosim.physics.instruments (through ctypes) both call these functions. Units: concentration in ppb,
 * voltage in V. See readme.md for the equations and the instrument facts.
 */
#ifndef PLUMECOSIM_FLUOROMETER_H
#define PLUMECOSIM_FLUOROMETER_H

#include <stdint.h>

#define FLUOR_V_MAX 5.0             /* V, top of the analog output (Cyclops-7: 0-5 V) */
#define FLUOR_FULL_SCALE_X1 1000.0  /* ppb over 0-5 V at gain x1; x10: 100 ppb, x100: 10 ppb */

/* 1 if gain is one of the Cyclops-7 ranges 1, 10, 100; else 0. */
int fluor_gain_valid(int gain);

/* Nominal calibration scale of a gain range, ppb per V: FLUOR_FULL_SCALE_X1 / (gain * FLUOR_V_MAX)
 * (200, 20, 2 ppb/V for gains 1, 10, 100); 0 for an invalid gain. */
double fluor_scale(int gain);

/* Analog output voltage of a concentration c (ppb): v = blank_voltage + c / fluor_scale(gain),
 * clipped to [0, FLUOR_V_MAX]. *saturated (may be NULL) is set to 1 when the unclipped voltage
 * reaches FLUOR_V_MAX, else 0. NaN for an invalid gain. */
double fluor_concentration_to_voltage(double c, int gain, double blank_voltage, int *saturated);

/* Concentration (ppb) from a voltage through the unit's calibration,
 * c = fluor_scale(gain) * (1 + scale_error) * (v - blank_voltage) + offset_error.
 * No detection-limit clamp here (see fluor_clamp_detection_limit). NaN for an invalid gain. */
double fluor_voltage_to_concentration(double v, int gain, double blank_voltage, double scale_error,
                                      double offset_error);

/* Volts per code of a bipolar ADC of `bits` bits over +-range (V): range / 2^(bits-1)
 * (ADS1115 at gain 2/3: 16 bits, +-6.144 V -> 187.5 uV). */
double fluor_adc_lsb(int bits, double range);

/* ADC code of voltage v: round-to-nearest of v / lsb, clamped to [-2^(bits-1), 2^(bits-1) - 1].
 * *clipped (may be NULL) is set to 1 when the code was clamped, else 0. */
int32_t fluor_adc_code(double v, int bits, double range, int *clipped);

/* Voltage of an ADC code: code * fluor_adc_lsb(bits, range). */
double fluor_code_to_voltage(int32_t code, int bits, double range);

/* Reading as the instrument reports it near its floor: max(c, detection_limit). */
double fluor_clamp_detection_limit(double c, double detection_limit);

/* Standard normal number, a pure function of (seed, stream, index): splitmix64 hashing of the
 * three integers gives two uniforms, Box-Muller (cosine branch) gives the normal. Independent
 * streams need no shared generator state, so one channel's settings never shift another's noise. */
double fluor_normal(uint64_t seed, uint32_t stream, uint64_t index);

#endif
