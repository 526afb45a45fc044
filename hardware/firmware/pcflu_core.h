/*
 * pcflu_core.h - portable core of the PCFLU four-fluorometer acquisition firmware.
 *
 * Plain C99, no AVR headers: framing, XOR checksum, sentence formatting, command
 * parsing, calibration and the auto-gain rule. The AVR firmware (main.c) and the
 * host test suite (compiled with the host gcc) use these same files.
 * The protocol is described in hardware/protocol.md.
 */
#ifndef PCFLU_CORE_H
#define PCFLU_CORE_H

#include <stddef.h>
#include <stdint.h>

#define PCFLU_CHANNELS 4
#define PCFLU_MAX_LINE 96          /* longest sentence incl. "$", "*HH\r\n" and NUL */
#define PCFLU_ADC_COUNTS 1024L     /* 10-bit ADC: V = counts * VREF / 1024 (datasheet) */
#define PCFLU_VREF_UV 5000000L     /* ADC reference (AVCC) in microvolts */
#define PCFLU_UP_COUNTS 82         /* switch to a higher gain below 8 % of full scale */
#define PCFLU_DOWN_COUNTS 921      /* switch to a lower gain above 90 % of full scale */
#define PCFLU_SAT_COUNTS 1020      /* saturated: reading at the top of the ADC range (clipped) */
#define PCFLU_SETTLE_SAMPLES 2     /* samples held after a gain switch (instrument settling) */
#define PCFLU_DEFAULT_SCALE_MPPB_PER_V 200000L /* 1000 ppb full scale over 5 V at gain x1 */

/* Error codes (negative); 0 is success. */
enum {
    PCFLU_OK = 0,
    PCFLU_E_FRAME = -1,    /* no leading '$', no '*', bad characters, too long */
    PCFLU_E_CHECKSUM = -2, /* checksum digits present but wrong or not hex */
    PCFLU_E_UNKNOWN = -3,  /* valid frame, unknown sentence or command */
    PCFLU_E_FIELDS = -4,   /* wrong number of fields */
    PCFLU_E_VALUE = -5,    /* field not a number or out of range */
    PCFLU_E_SPACE = -6     /* output buffer too small */
};

/* Status bits of the measurement sentence. */
#define PCFLU_ST_SATURATED(ch) (1u << (ch))      /* bits 0..3 */
#define PCFLU_ST_SETTLING(ch) (1u << (4 + (ch))) /* bits 4..7 */
#define PCFLU_ST_RX_ERROR (1u << 8)              /* a bad command frame since the last sentence */
#define PCFLU_ST_BLANK_SET (1u << 9)             /* the blank was calibrated since the last sentence */
#define PCFLU_ST_FIXED_GAIN (1u << 10)           /* gains fixed by command (auto-gain off) */

typedef struct {
    uint16_t seq;
    uint32_t board_ms;
    int32_t conc_mppb[PCFLU_CHANNELS]; /* concentration, milli-ppb */
    uint8_t gain_index[PCFLU_CHANNELS]; /* 0: x1, 1: x10, 2: x100 */
    uint16_t status;
} pcflu_measurement;

typedef enum {
    PCFLU_CMD_GAIN_AUTO,
    PCFLU_CMD_GAIN_FIXED,
    PCFLU_CMD_RATE,
    PCFLU_CMD_BLANK_MEASURE,
    PCFLU_CMD_BLANK_SET
} pcflu_command_kind;

typedef struct {
    pcflu_command_kind kind;
    uint8_t gain_index[PCFLU_CHANNELS]; /* GAIN,FIXED */
    uint8_t rate_hz;                    /* RATE: 1, 2, 4, 5 or 10 */
    int32_t blank_mv[PCFLU_CHANNELS];   /* BLANK,<mV x4> */
} pcflu_command;

typedef struct {
    uint8_t gain_index; /* current gain 0..2 */
    uint8_t settle;     /* samples left to hold after a switch */
} pcflu_gain_state;

/* XOR of the n characters of s. */
uint8_t pcflu_checksum(const char *s, size_t n);

/* Write "$<body>*HH\r\n" and a NUL into out; return its length (without NUL) or PCFLU_E_SPACE. */
int pcflu_frame(char *out, size_t cap, const char *body, size_t body_len);

/*
 * Check a received line "$<body>*HH" (optionally followed by "\r\n" or "\n").
 * On success return PCFLU_OK and set body and body_len to the body (between '$' and '*').
 */
int pcflu_unframe(const char *line, size_t n, const char **body, size_t *body_len);

/* Format a measurement sentence (framed); return its length or an error code. */
int pcflu_format_measurement(char *out, size_t cap, const pcflu_measurement *m);

/*
 * Parse a framed command line "$PCCMD,...*HH"; return PCFLU_OK or an error code. On PCFLU_E_FIELDS
 * and PCFLU_E_VALUE the command word was recognised and cmd->kind names it (for the ERR ack).
 */
int pcflu_parse_command(const char *line, size_t n, pcflu_command *cmd);

/* Name of a command kind as used in the acknowledgement ("GAIN", "RATE", "BLANK"). */
const char *pcflu_command_name(pcflu_command_kind kind);

/* Format "$PCACK,<name>,OK*HH" (err == 0) or "$PCACK,<name>,ERR,<reason>*HH". */
int pcflu_format_ack(char *out, size_t cap, const char *name, int err);

/* Gain factor 1, 10, 100 of a gain index 0, 1, 2. */
int32_t pcflu_gain_factor(uint8_t gain_index);

/* Input voltage in microvolts of the sum of n_avg ADC conversions. */
int32_t pcflu_adc_to_uv(uint32_t adc_sum, uint8_t n_avg);

/*
 * Calibration: conc = scale * (V - V_blank) / gain, in milli-ppb, rounded to nearest.
 * scale_mppb_per_v is the concentration per volt at gain x1 in milli-ppb per volt.
 */
int32_t pcflu_conc_mppb(int32_t v_uv, int32_t blank_uv, int32_t scale_mppb_per_v, uint8_t gain_index);

/*
 * Auto-gain rule for one channel, given the averaged ADC reading (counts 0..1023) taken at the
 * current gain. Returns 1 when the gain changed (the caller drives the new gain lines), else 0.
 * Up one step below PCFLU_UP_COUNTS, down one step above PCFLU_DOWN_COUNTS; the 8 %/90 % band
 * is the hysteresis (a x10 step maps 8 % to 80 % < 90 %). No switch while settling.
 */
int pcflu_auto_gain(pcflu_gain_state *s, uint16_t adc_avg);

#endif
