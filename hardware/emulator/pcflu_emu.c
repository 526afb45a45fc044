/*
 * pcflu_emu.c - emulated PCFLU acquisition board: the real firmware ELF on libsimavr.
 *
 *   pcflu_emu FIRMWARE.elf [PORT]
 *
 * Loads the ELF (its .mmcu section names the MCU, clock and voltages), exposes UART0 as a
 * pseudo-terminal of its own (raw mode), listens on 127.0.0.1:PORT (0 or absent: any free
 * port) for one client at a time, and prints on stdout, then flushes:
 *     PTY /dev/pts/N
 *     PORT n
 * Socket line protocol (ASCII, '\n' terminated):
 *     client -> emulator  "V v1 v2 v3 v4"   fluorometer voltages on ADC0..ADC3, volts
 *                         "Q"               quit
 *     emulator -> client  "G g1 g2 g3 g4"   gains the firmware drives (1, 10, 100; 0 if both
 *                                           lines of a channel are high), sent on connect and on
 *                                           every change
 * The emulated time is paced to the wall clock: the host runs 1 ms slices of AVR cycles and
 * waits (serving the pty and the socket) until the wall clock catches up.
 * If stdin is a pipe, the emulator quits when it is closed (so it never outlives its parent).
 */
#define _GNU_SOURCE /* ppoll, posix_openpt */
#include <arpa/inet.h>
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <netinet/in.h>
#include <poll.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include <simavr/avr_adc.h>
#include <simavr/avr_uart.h>
#include <simavr/sim_avr.h>
#include <simavr/sim_elf.h>
#include <simavr/sim_irq.h>
#include <simavr/sim_time.h>

#define PORTB_ADDR 0x25 /* data-space addresses of the port output registers */
#define PORTD_ADDR 0x2B
#define SLICE_US 1000
#define QUEUE_SIZE 4096

typedef struct {
    unsigned char data[QUEUE_SIZE];
    size_t len;
} byte_queue;

static byte_queue to_pty;   /* UART0 output waiting for the pty */
static byte_queue to_uart;  /* pty input waiting for UART0 */
static int uart_xon = 1;
static volatile sig_atomic_t quit;

static void queue_push(byte_queue *q, const unsigned char *b, size_t n)
{
    if (q->len + n > QUEUE_SIZE) {
        n = QUEUE_SIZE - q->len; /* overflow: drop, like a UART without flow control */
    }
    memcpy(q->data + q->len, b, n);
    q->len += n;
}

static void queue_pop(byte_queue *q, size_t n)
{
    memmove(q->data, q->data + n, q->len - n);
    q->len -= n;
}

static void uart_output_hook(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)param;
    unsigned char b = (unsigned char)value;
    queue_push(&to_pty, &b, 1);
}

static void uart_xon_hook(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)value;
    (void)param;
    uart_xon = 1;
}

static void uart_xoff_hook(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)value;
    (void)param;
    uart_xon = 0;
}

static void no_sleep(avr_t *avr, avr_cycle_count_t how_long)
{
    (void)avr;
    (void)how_long; /* the main loop paces the emulated time to the wall clock */
}

static void on_signal(int sig)
{
    (void)sig;
    quit = 1;
}

static int64_t now_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000000000LL + ts.tv_nsec;
}

static int gain_of(unsigned bits)
{
    return bits == 0 ? 1 : (bits == 1 ? 10 : (bits == 2 ? 100 : 0));
}

static void read_gains(avr_t *avr, int gains[4])
{
    unsigned d = avr->data[PORTD_ADDR], b = avr->data[PORTB_ADDR];
    gains[0] = gain_of((d >> 4) & 3); /* PD4 x10, PD5 x100 */
    gains[1] = gain_of((d >> 6) & 3); /* PD6 x10, PD7 x100 */
    gains[2] = gain_of(b & 3);        /* PB0 x10, PB1 x100 */
    gains[3] = gain_of((b >> 2) & 3); /* PB2 x10, PB3 x100 */
}

static int open_pty(char *name, size_t cap, int *slave_fd)
{
    int master = posix_openpt(O_RDWR | O_NOCTTY);
    if (master < 0 || grantpt(master) || unlockpt(master)) return -1;
    const char *slave_name = ptsname(master);
    if (!slave_name) return -1;
    snprintf(name, cap, "%s", slave_name);
    /* keep a slave open in raw mode: no echo (the board must not read back its own output),
     * no line editing, and no EIO on the master while no reader is attached */
    *slave_fd = open(name, O_RDWR | O_NOCTTY);
    if (*slave_fd < 0) return -1;
    struct termios tio;
    tcgetattr(*slave_fd, &tio);
    cfmakeraw(&tio);
    cfsetispeed(&tio, B115200);
    cfsetospeed(&tio, B115200);
    tcsetattr(*slave_fd, TCSANOW, &tio);
    fcntl(master, F_SETFL, fcntl(master, F_GETFL) | O_NONBLOCK);
    return master;
}

static int open_listener(int port)
{
    int fd = socket(AF_INET, SOCK_STREAM, 0);
    int one = 1;
    setsockopt(fd, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
    struct sockaddr_in addr = {0};
    addr.sin_family = AF_INET;
    addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    addr.sin_port = htons((uint16_t)port);
    if (bind(fd, (struct sockaddr *)&addr, sizeof addr) || listen(fd, 1)) return -1;
    return fd;
}

static int bound_port(int fd)
{
    struct sockaddr_in addr;
    socklen_t len = sizeof addr;
    getsockname(fd, (struct sockaddr *)&addr, &len);
    return ntohs(addr.sin_port);
}

static void send_gains(int client, const int g[4])
{
    char line[64];
    int n = snprintf(line, sizeof line, "G %d %d %d %d\n", g[0], g[1], g[2], g[3]);
    if (client >= 0 && send(client, line, (size_t)n, MSG_NOSIGNAL) < 0) {
        fprintf(stderr, "pcflu_emu: send to client failed: %s\n", strerror(errno));
    }
}

/* Handle one socket line; returns 0, or 1 to quit. */
static int handle_line(avr_t *avr, const char *line)
{
    if (line[0] == 'Q') return 1;
    double v[4];
    if (sscanf(line, "V %lf %lf %lf %lf", &v[0], &v[1], &v[2], &v[3]) != 4) {
        fprintf(stderr, "pcflu_emu: bad socket line (expected 'V v1 v2 v3 v4'): %s\n", line);
        return 0;
    }
    for (int ch = 0; ch < 4; ch++) {
        double mv = round(v[ch] * 1000.0);
        mv = mv < 0 ? 0 : (mv > avr->avcc ? avr->avcc : mv);
        avr_raise_irq(avr_io_getirq(avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_ADC0 + ch), (uint32_t)mv);
    }
    return 0;
}

int main(int argc, char **argv)
{
    if (argc < 2 || argc > 3) {
        fprintf(stderr, "usage: pcflu_emu FIRMWARE.elf [PORT]\n");
        return 2;
    }
    /* libsimavr prints its loader messages on stdout: send them to stderr, stdout is our contract */
    int saved_stdout = dup(STDOUT_FILENO);
    dup2(STDERR_FILENO, STDOUT_FILENO);
    elf_firmware_t fw;
    memset(&fw, 0, sizeof fw);
    if (elf_read_firmware(argv[1], &fw) != 0 || fw.mmcu[0] == '\0') {
        fprintf(stderr, "pcflu_emu: cannot read firmware ELF %s (or it has no .mmcu section)\n", argv[1]);
        return 1;
    }
    avr_t *avr = avr_make_mcu_by_name(fw.mmcu);
    if (!avr) {
        fprintf(stderr, "pcflu_emu: unknown MCU %s\n", fw.mmcu);
        return 1;
    }
    avr_init(avr);
    avr->log = LOG_WARNING;
    avr_load_firmware(avr, &fw);
    if (!avr->frequency) avr->frequency = 16000000;
    if (!avr->vcc) avr->vcc = avr->avcc = avr->aref = 5000;
    avr->sleep = no_sleep;

    uint32_t flags = 0;
    avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
    flags &= ~(uint32_t)AVR_UART_FLAG_STDIO;
    avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT), uart_output_hook, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON), uart_xon_hook, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF), uart_xoff_hook, NULL);
    avr_irq_t *uart_in = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);

    char pty_name[128];
    int slave_fd = -1;
    int master = open_pty(pty_name, sizeof pty_name, &slave_fd);
    int listener = open_listener(argc == 3 ? atoi(argv[2]) : 0);
    if (master < 0 || listener < 0) {
        fprintf(stderr, "pcflu_emu: cannot open the pty or the socket: %s\n", strerror(errno));
        return 1;
    }
    fflush(stdout);
    dup2(saved_stdout, STDOUT_FILENO);
    close(saved_stdout);
    printf("PTY %s\nPORT %d\n", pty_name, bound_port(listener));
    fflush(stdout);
    signal(SIGTERM, on_signal);
    signal(SIGINT, on_signal);

    struct stat stdin_stat;
    int watch_stdin = fstat(STDIN_FILENO, &stdin_stat) == 0 && S_ISFIFO(stdin_stat.st_mode);
    int client = -1, gains[4], sent_gains[4] = {-1, -1, -1, -1};
    char sock_line[256];
    size_t sock_len = 0;
    int64_t t0 = now_ns();
    avr_cycle_count_t c0 = avr->cycle;
    while (!quit) {
        avr_cycle_count_t target = avr->cycle + avr_usec_to_cycles(avr, SLICE_US);
        while (avr->cycle < target) {
            int state = avr_run(avr);
            if (state == cpu_Done || state == cpu_Crashed) {
                fprintf(stderr, "pcflu_emu: firmware stopped (state %d)\n", state);
                quit = 1;
                break;
            }
        }
        read_gains(avr, gains);
        if (memcmp(gains, sent_gains, sizeof gains) != 0 && client >= 0) {
            send_gains(client, gains);
            memcpy(sent_gains, gains, sizeof gains);
        }
        if (to_pty.len) {
            ssize_t n = write(master, to_pty.data, to_pty.len);
            if (n > 0) {
                queue_pop(&to_pty, (size_t)n);
            } else if (n < 0 && errno == EAGAIN) {
                to_pty.len = 0; /* nobody reads the pty and its buffer is full: drop */
            }
        }
        while (uart_xon && to_uart.len) {
            uint8_t b = to_uart.data[0];
            queue_pop(&to_uart, 1);
            avr_raise_irq(uart_in, b);
        }
        int64_t sim_ns = (int64_t)avr_cycles_to_nsec(avr, avr->cycle - c0);
        int64_t behind = now_ns() - t0 - sim_ns;
        if (behind > 200000000LL) {
            fprintf(stderr, "pcflu_emu: %.0f ms behind the wall clock, resynchronising\n", behind / 1e6);
            t0 += behind;
        }
        for (;;) {
            int64_t wait = sim_ns - (now_ns() - t0);
            struct pollfd fds[3] = {{master, POLLIN, 0},
                                    {client >= 0 ? client : listener, POLLIN, 0},
                                    {watch_stdin ? STDIN_FILENO : -1, POLLIN, 0}};
            wait = wait > 0 ? wait : 0;
            struct timespec ts = {(time_t)(wait / 1000000000LL), (long)(wait % 1000000000LL)};
            if (ppoll(fds, 3, &ts, NULL) <= 0) break;
            if (fds[2].revents & (POLLIN | POLLHUP)) {
                char discard[64];
                if (read(STDIN_FILENO, discard, sizeof discard) <= 0) {
                    quit = 1; /* the parent went away */
                    break;
                }
            }
            if (fds[0].revents & POLLIN) {
                unsigned char buf[256];
                ssize_t n = read(master, buf, sizeof buf);
                if (n > 0) queue_push(&to_uart, buf, (size_t)n);
            }
            if (client < 0 && (fds[1].revents & POLLIN)) {
                client = accept(listener, NULL, NULL);
                sock_len = 0;
                read_gains(avr, gains);
                send_gains(client, gains);
                memcpy(sent_gains, gains, sizeof gains);
            } else if (client >= 0 && (fds[1].revents & (POLLIN | POLLHUP | POLLERR))) {
                ssize_t n = recv(client, sock_line + sock_len, sizeof sock_line - 1 - sock_len, 0);
                if (n <= 0) {
                    close(client);
                    client = -1;
                    continue;
                }
                sock_len += (size_t)n;
                char *nl;
                while ((nl = memchr(sock_line, '\n', sock_len)) != NULL) {
                    *nl = '\0';
                    if (handle_line(avr, sock_line)) quit = 1;
                    size_t used = (size_t)(nl - sock_line) + 1;
                    memmove(sock_line, nl + 1, sock_len - used);
                    sock_len -= used;
                }
                if (sock_len == sizeof sock_line - 1) sock_len = 0; /* overlong line: drop */
            }
            if (wait <= 0) break;
        }
    }
    if (client >= 0) close(client);
    close(listener);
    close(slave_fd);
    close(master);
    avr_terminate(avr);
    return 0;
}
