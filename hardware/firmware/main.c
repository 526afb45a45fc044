/*
 * main.c - PCFLU acquisition firmware for an ATmega328P at 16 MHz (AVR specific part).
 *
 * Every sample period (10 Hz default, Timer1 compare interrupt, CPU idle-sleeps in between):
 * reads the four fluorometer voltages on ADC0..ADC3 (AVCC reference, PCFLU_N_AVG conversions
 * averaged), applies the auto-gain rule and drives the gain lines (pin map in
 * hardware/wiring.md), converts to concentration with the calibration and sends one $PCFLU
 * sentence over UART0 (115200 8N1, interrupt driven). Command sentences ($PCCMD) received on
 * UART0 are executed and acknowledged ($PCACK). The logic lives in pcflu_core.c.
 */
#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/sleep.h>
#include <util/atomic.h>

#include "avr_mcu_section.h"
#include "pcflu_core.h"

AVR_MCU(F_CPU, "atmega328p");
AVR_MCU_VOLTAGES(5000, 5000, 5000);

#define PCFLU_N_AVG 4
#define TICK_HZ 100 /* Timer1 base tick */
#define BAUD_UBRR 16 /* 115200 baud with U2X at 16 MHz */

/* ---- UART0: interrupt-driven transmit ring and receive line buffer ---- */
#define TX_SIZE 256 /* power of two */
static volatile uint8_t tx_buf[TX_SIZE];
static volatile uint16_t tx_head, tx_tail;

static char rx_line[PCFLU_MAX_LINE];
static volatile uint8_t rx_len;
static volatile uint8_t rx_ready;    /* a complete line waits in rx_line */
static volatile uint8_t rx_overflow; /* a line longer than the buffer was dropped */

static volatile uint8_t tick_count;
static volatile uint8_t sample_due;
static volatile uint32_t board_ms;

ISR(USART_UDRE_vect)
{
    if (tx_head == tx_tail) {
        UCSR0B &= (uint8_t)~_BV(UDRIE0);
        return;
    }
    UDR0 = tx_buf[tx_tail];
    tx_tail = (tx_tail + 1) & (TX_SIZE - 1);
}

ISR(USART_RX_vect)
{
    char c = (char)UDR0;
    if (rx_ready) {
        return; /* previous line not yet handled: drop bytes (host waits for the ack) */
    }
    if (c == '$') {
        rx_len = 0; /* resynchronise on every start of sentence */
    }
    if (rx_len < PCFLU_MAX_LINE - 1) {
        rx_line[rx_len++] = c;
    } else {
        rx_len = 0;
        rx_overflow = 1;
    }
    if (c == '\n') {
        rx_ready = 1;
    }
}

ISR(TIMER1_COMPA_vect)
{
    board_ms += 1000 / TICK_HZ;
    tick_count++;
}

static void uart_send(const char *s, int n)
{
    for (int k = 0; k < n; k++) {
        uint16_t next = (tx_head + 1) & (TX_SIZE - 1);
        while (next == tx_tail) {
            /* ring full: wait for the UDRE interrupt to drain it */
        }
        tx_buf[tx_head] = (uint8_t)s[k];
        tx_head = next;
        UCSR0B |= _BV(UDRIE0);
    }
}

/* ---- gain lines: channel -> (x10 pin, x100 pin), see hardware/wiring.md ----
 * PD2/PD3 (INT0/INT1) are left free: besides being the natural interrupt inputs, driving them as
 * outputs makes simavr poll the level interrupts every cycle (no sleep, 10x the host CPU). */
static void drive_gain(uint8_t ch, uint8_t gain_index)
{
    uint8_t bits = (uint8_t)((gain_index == 1) | ((gain_index == 2) << 1));
    if (ch < 2) {
        uint8_t shift = (uint8_t)(4 + 2 * ch); /* PD4/PD5, PD6/PD7 */
        PORTD = (uint8_t)((PORTD & ~(3u << shift)) | (bits << shift));
    } else {
        uint8_t shift = (uint8_t)(2 * (ch - 2)); /* PB0/PB1, PB2/PB3 */
        PORTB = (uint8_t)((PORTB & ~(3u << shift)) | (bits << shift));
    }
}

static uint16_t adc_read(uint8_t ch)
{
    ADMUX = (uint8_t)(_BV(REFS0) | ch); /* AVCC reference, right adjusted */
    ADCSRA |= _BV(ADSC);
    while (ADCSRA & _BV(ADSC)) {
    }
    return ADC;
}

static void hardware_init(void)
{
    DDRD |= 0xF0; /* PD4..PD7 gain lines */
    DDRB |= 0x0F; /* PB0..PB3 gain lines */
    UBRR0 = BAUD_UBRR;
    UCSR0A = _BV(U2X0);
    UCSR0B = _BV(RXEN0) | _BV(TXEN0) | _BV(RXCIE0);
    UCSR0C = _BV(UCSZ01) | _BV(UCSZ00);
    ADCSRA = _BV(ADEN) | _BV(ADPS2) | _BV(ADPS1) | _BV(ADPS0); /* 125 kHz ADC clock */
    TCCR1A = 0;
    TCCR1B = _BV(WGM12) | _BV(CS11) | _BV(CS10); /* CTC, clk/64 */
    OCR1A = (uint16_t)(F_CPU / 64 / TICK_HZ - 1);
    TIMSK1 = _BV(OCIE1A);
    set_sleep_mode(SLEEP_MODE_IDLE);
}

int main(void)
{
    pcflu_gain_state gain[PCFLU_CHANNELS] = {{0, 0}, {0, 0}, {0, 0}, {0, 0}};
    int32_t blank_uv[PCFLU_CHANNELS] = {0, 0, 0, 0};
    int32_t held_mppb[PCFLU_CHANNELS] = {0, 0, 0, 0};
    pcflu_measurement m = {0};
    uint8_t auto_gain = 1, blank_pending = 0, period_ticks = TICK_HZ / 10;
    uint16_t pending_status = 0;
    char out[PCFLU_MAX_LINE];

    hardware_init();
    for (uint8_t ch = 0; ch < PCFLU_CHANNELS; ch++) {
        drive_gain(ch, 0);
    }
    sei();
    for (;;) {
        cli();
        if (tick_count < period_ticks && !rx_ready) {
            sleep_enable();
            sei();
            sleep_cpu();
            sleep_disable();
        }
        sei();
        if (rx_ready) {
            pcflu_command cmd;
            int err = pcflu_parse_command(rx_line, rx_len, &cmd);
            if (err == PCFLU_E_FRAME || err == PCFLU_E_CHECKSUM) {
                pending_status |= PCFLU_ST_RX_ERROR; /* not acknowledged: may be line noise */
            } else {
                const char *name = err == PCFLU_E_UNKNOWN ? "?" : pcflu_command_name(cmd.kind);
                if (err == PCFLU_OK) {
                    if (cmd.kind == PCFLU_CMD_GAIN_AUTO) {
                        auto_gain = 1;
                    } else if (cmd.kind == PCFLU_CMD_GAIN_FIXED) {
                        auto_gain = 0;
                        for (uint8_t ch = 0; ch < PCFLU_CHANNELS; ch++) {
                            if (gain[ch].gain_index != cmd.gain_index[ch]) {
                                gain[ch].gain_index = cmd.gain_index[ch];
                                gain[ch].settle = PCFLU_SETTLE_SAMPLES;
                                drive_gain(ch, cmd.gain_index[ch]);
                            }
                        }
                    } else if (cmd.kind == PCFLU_CMD_RATE) {
                        period_ticks = (uint8_t)(TICK_HZ / cmd.rate_hz);
                    } else if (cmd.kind == PCFLU_CMD_BLANK_MEASURE) {
                        blank_pending = 1;
                    } else {
                        for (uint8_t ch = 0; ch < PCFLU_CHANNELS; ch++) {
                            blank_uv[ch] = cmd.blank_mv[ch] * 1000L;
                        }
                        pending_status |= PCFLU_ST_BLANK_SET;
                    }
                }
                int n = pcflu_format_ack(out, sizeof out, name, err);
                uart_send(out, n);
            }
            ATOMIC_BLOCK(ATOMIC_RESTORESTATE)
            {
                rx_len = 0;
                rx_ready = 0;
            }
        }
        if (rx_overflow) {
            rx_overflow = 0;
            pending_status |= PCFLU_ST_RX_ERROR;
        }
        if (tick_count < period_ticks) {
            continue;
        }
        ATOMIC_BLOCK(ATOMIC_RESTORESTATE)
        {
            tick_count = 0;
            m.board_ms = board_ms;
        }
        uint16_t status = pending_status;
        pending_status = 0;
        for (uint8_t ch = 0; ch < PCFLU_CHANNELS; ch++) {
            uint32_t sum = 0;
            adc_read(ch); /* discard the first conversion after the multiplexer switch */
            for (uint8_t k = 0; k < PCFLU_N_AVG; k++) {
                sum += adc_read(ch);
            }
            uint16_t avg = (uint16_t)((sum + PCFLU_N_AVG / 2) / PCFLU_N_AVG);
            int32_t v_uv = pcflu_adc_to_uv(sum, PCFLU_N_AVG);
            uint8_t measured_gain = gain[ch].gain_index;
            if (blank_pending) {
                blank_uv[ch] = v_uv; /* the blank is an output offset, the same at every gain */
            }
            if (gain[ch].settle > 0) {
                status |= PCFLU_ST_SETTLING(ch);
                m.conc_mppb[ch] = held_mppb[ch];
                if (!auto_gain) {
                    gain[ch].settle--;
                }
            } else {
                m.conc_mppb[ch] =
                    pcflu_conc_mppb(v_uv, blank_uv[ch], PCFLU_DEFAULT_SCALE_MPPB_PER_V, measured_gain);
                held_mppb[ch] = m.conc_mppb[ch];
            }
            if (avg >= PCFLU_SAT_COUNTS) {
                status |= PCFLU_ST_SATURATED(ch);
            }
            m.gain_index[ch] = measured_gain;
            if (auto_gain && pcflu_auto_gain(&gain[ch], avg)) {
                drive_gain(ch, gain[ch].gain_index);
            }
        }
        if (blank_pending) {
            blank_pending = 0;
            status |= PCFLU_ST_BLANK_SET;
        }
        if (!auto_gain) {
            status |= PCFLU_ST_FIXED_GAIN;
        }
        m.status = status;
        int n = pcflu_format_measurement(out, sizeof out, &m);
        uart_send(out, n);
        m.seq++;
    }
}
