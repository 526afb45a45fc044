/* test_core.c - host unit tests of the portable firmware core (make -C hardware/firmware test). */
#include <stdio.h>
#include <string.h>

#include "pcflu_core.h"

static int failures;

#define CHECK(cond)                                                                                        \
    do {                                                                                                   \
        if (!(cond)) {                                                                                     \
            printf("FAIL %s:%d: %s\n", __FILE__, __LINE__, #cond);                                         \
            failures++;                                                                                    \
        }                                                                                                  \
    } while (0)

static int parse(const char *line, pcflu_command *cmd)
{
    return pcflu_parse_command(line, strlen(line), cmd);
}

static void test_checksum_and_frame(void)
{
    char out[PCFLU_MAX_LINE];
    CHECK(pcflu_checksum("", 0) == 0);
    CHECK(pcflu_checksum("AB", 2) == ('A' ^ 'B'));
    int n = pcflu_frame(out, sizeof out, "PCCMD,RATE,5", 12);
    /* XOR of the body bytes = 0x6E (computed independently with Python's functools.reduce) */
    CHECK(n == 18 && strcmp(out, "$PCCMD,RATE,5*6E\r\n") == 0);
    CHECK(pcflu_frame(out, 10, "PCCMD,RATE,5", 12) == PCFLU_E_SPACE);
    const char *body;
    size_t len;
    CHECK(pcflu_unframe(out, (size_t)n, &body, &len) == PCFLU_OK && len == 12 && memcmp(body, "PCCMD", 5) == 0);
    CHECK(pcflu_unframe("$PCCMD,RATE,5*6e", 16, &body, &len) == PCFLU_OK);
    CHECK(pcflu_unframe("$PCCMD,RATE,5*6F\r\n", 18, &body, &len) == PCFLU_E_CHECKSUM);
    CHECK(pcflu_unframe("$PCCMD,RATE,5*6G", 16, &body, &len) == PCFLU_E_CHECKSUM);
    CHECK(pcflu_unframe("PCCMD,RATE,5*6E", 15, &body, &len) == PCFLU_E_FRAME);
    CHECK(pcflu_unframe("$PCCMD,RATE,5*6", 15, &body, &len) == PCFLU_E_FRAME);
    CHECK(pcflu_unframe("$PC$MD*00", 9, &body, &len) == PCFLU_E_FRAME);
    CHECK(pcflu_unframe("", 0, &body, &len) == PCFLU_E_FRAME);
}

static void test_measurement_format(void)
{
    pcflu_measurement m = {65535, 4294967295u, {0, 1, -1500, 1000000}, {0, 1, 2, 0}, 0x0A21};
    char out[PCFLU_MAX_LINE];
    int n = pcflu_format_measurement(out, sizeof out, &m);
    const char *expect_body = "PCFLU,65535,4294967295,0.000,0.001,-1.500,1000.000,1,10,100,1,0A21";
    char expect[PCFLU_MAX_LINE];
    int ne = pcflu_frame(expect, sizeof expect, expect_body, strlen(expect_body));
    CHECK(n == ne && strcmp(out, expect) == 0);
    /* the longest sentence of the calibrated range (+-1000 ppb) fits the line buffer ... */
    pcflu_measurement worst = {65535, 4294967295u, {-1000000, -1000000, -1000000, -1000000}, {2, 2, 2, 2}, 0xFFFF};
    CHECK(pcflu_format_measurement(out, sizeof out, &worst) == 89);
    /* ... and one beyond any calibration is refused, not overflowed */
    for (int ch = 0; ch < PCFLU_CHANNELS; ch++) worst.conc_mppb[ch] = -2147483647;
    CHECK(pcflu_format_measurement(out, sizeof out, &worst) == PCFLU_E_SPACE);
}

static void test_commands(void)
{
    pcflu_command c;
    char line[PCFLU_MAX_LINE];
    const char *body;
#define FRAMED(text) (body = (text), pcflu_frame(line, sizeof line, body, strlen(body)), line)
    CHECK(parse(FRAMED("PCCMD,GAIN,AUTO"), &c) == PCFLU_OK && c.kind == PCFLU_CMD_GAIN_AUTO);
    CHECK(parse(FRAMED("PCCMD,GAIN,FIXED,1,10,100,10"), &c) == PCFLU_OK && c.kind == PCFLU_CMD_GAIN_FIXED &&
          c.gain_index[0] == 0 && c.gain_index[1] == 1 && c.gain_index[2] == 2 && c.gain_index[3] == 1);
    CHECK(parse(FRAMED("PCCMD,GAIN,FIXED,1,10,100"), &c) == PCFLU_E_FIELDS);
    CHECK(parse(FRAMED("PCCMD,GAIN,FIXED,1,10,100,5"), &c) == PCFLU_E_VALUE);
    CHECK(parse(FRAMED("PCCMD,GAIN,FIXED,1,10,100,1x"), &c) == PCFLU_E_VALUE);
    CHECK(parse(FRAMED("PCCMD,GAIN,MAX"), &c) == PCFLU_E_VALUE);
    CHECK(parse(FRAMED("PCCMD,RATE,4"), &c) == PCFLU_OK && c.kind == PCFLU_CMD_RATE && c.rate_hz == 4);
    CHECK(parse(FRAMED("PCCMD,RATE,3"), &c) == PCFLU_E_VALUE && c.kind == PCFLU_CMD_RATE);
    CHECK(parse(FRAMED("PCCMD,RATE,"), &c) == PCFLU_E_VALUE);
    CHECK(parse(FRAMED("PCCMD,RATE,10,1"), &c) == PCFLU_E_FIELDS);
    CHECK(parse(FRAMED("PCCMD,BLANK"), &c) == PCFLU_OK && c.kind == PCFLU_CMD_BLANK_MEASURE);
    CHECK(parse(FRAMED("PCCMD,BLANK,0,25,5000,7"), &c) == PCFLU_OK && c.kind == PCFLU_CMD_BLANK_SET &&
          c.blank_mv[1] == 25 && c.blank_mv[2] == 5000);
    CHECK(parse(FRAMED("PCCMD,BLANK,0,25,5001,7"), &c) == PCFLU_E_VALUE);
    CHECK(parse(FRAMED("PCCMD,BLANK,0,25,-1,7"), &c) == PCFLU_E_VALUE &&
          strcmp(pcflu_command_name(c.kind), "BLANK") == 0);
    CHECK(parse(FRAMED("PCCMD,RESET"), &c) == PCFLU_E_UNKNOWN);
    CHECK(parse(FRAMED("GPGGA,1,2"), &c) == PCFLU_E_UNKNOWN);
    CHECK(parse(FRAMED("PCCMD,GAIN,FIXED,1,1,1,1,1,1"), &c) == PCFLU_E_FIELDS);
    CHECK(parse("$PCCMD,RATE,5*00\r\n", &c) == PCFLU_E_CHECKSUM);
    CHECK(strcmp(pcflu_command_name(PCFLU_CMD_BLANK_SET), "BLANK") == 0);
    char ack[PCFLU_MAX_LINE];
    pcflu_format_ack(ack, sizeof ack, "RATE", PCFLU_OK);
    CHECK(strncmp(ack, "$PCACK,RATE,OK*", 15) == 0);
    pcflu_format_ack(ack, sizeof ack, "?", PCFLU_E_UNKNOWN);
    CHECK(strncmp(ack, "$PCACK,?,ERR,UNKNOWN*", 21) == 0);
}

static void test_calibration(void)
{
    /* 4 conversions of full scale 1023 counts: 4092 * 5 V / 4096 = 4.995117 V (rounded to 1 uV) */
    CHECK(pcflu_adc_to_uv(4092, 4) == 4995117);
    CHECK(pcflu_adc_to_uv(0, 4) == 0);
    /* 200 ppb/V * 2.5 V = 500 ppb at x1, 50 at x10, 5 at x100 */
    CHECK(pcflu_conc_mppb(2500000, 0, 200000, 0) == 500000);
    CHECK(pcflu_conc_mppb(2500000, 0, 200000, 1) == 50000);
    CHECK(pcflu_conc_mppb(2500000, 0, 200000, 2) == 5000);
    /* blank subtraction, negative readings below the blank, rounding half away from zero */
    CHECK(pcflu_conc_mppb(100000, 100000, 200000, 0) == 0);
    CHECK(pcflu_conc_mppb(99000, 100000, 200000, 0) == -200);
    CHECK(pcflu_conc_mppb(25, 0, 200000, 2) == 0);   /* 0.05 mppb -> 0 */
    CHECK(pcflu_conc_mppb(250, 0, 200000, 2) == 1);  /* 0.5 mppb -> 1 */
    CHECK(pcflu_conc_mppb(-250, 0, 200000, 2) == -1);
}

static void test_auto_gain(void)
{
    pcflu_gain_state s = {0, 0};
    /* mid-range: no switch */
    CHECK(pcflu_auto_gain(&s, 500) == 0 && s.gain_index == 0);
    /* below 8 %: up to x10, then two settling samples with no switch even if still low */
    CHECK(pcflu_auto_gain(&s, 50) == 1 && s.gain_index == 1 && s.settle == PCFLU_SETTLE_SAMPLES);
    CHECK(pcflu_auto_gain(&s, 10) == 0 && pcflu_auto_gain(&s, 10) == 0 && s.gain_index == 1);
    CHECK(pcflu_auto_gain(&s, 10) == 1 && s.gain_index == 2);
    s.settle = 0;
    /* at the top gain it stays, however low the reading */
    CHECK(pcflu_auto_gain(&s, 0) == 0 && s.gain_index == 2);
    /* hysteresis band: 8 %..90 % never switches */
    for (uint16_t a = PCFLU_UP_COUNTS; a <= PCFLU_DOWN_COUNTS; a++) {
        CHECK(pcflu_auto_gain(&s, a) == 0);
    }
    CHECK(pcflu_auto_gain(&s, 1000) == 1 && s.gain_index == 1);
    s.settle = 0;
    CHECK(pcflu_auto_gain(&s, 1023) == 1 && s.gain_index == 0);
    s.settle = 0;
    CHECK(pcflu_auto_gain(&s, 1023) == 0 && s.gain_index == 0);
    /* a x10 step maps the up threshold inside the band: no chatter */
    CHECK(PCFLU_UP_COUNTS * 10 < PCFLU_DOWN_COUNTS && PCFLU_DOWN_COUNTS / 10 > PCFLU_UP_COUNTS - 1);
}

int main(void)
{
    test_checksum_and_frame();
    test_measurement_format();
    test_commands();
    test_calibration();
    test_auto_gain();
    printf("%s (%d failures)\n", failures ? "FAILED" : "OK", failures);
    return failures ? 1 : 0;
}
