/* uart_pty -- run the unmodified catapult_player ELF in libsimavr with UART0 on a pseudo-terminal.
 *
 *   uart_pty FIRMWARE.elf MAX_S [TRACE.csv]
 *
 * Simulates an ATmega328P at 16 MHz, paced to real time (one simulated second per wall-clock
 * second, so that a host's timeouts mean what they say), for at most MAX_S seconds. UART0 is
 * bridged to the master side of a new pseudo-terminal: every byte the firmware sends is written
 * to it, every byte a host writes to the slave side is injected into UART0 (UART_IRQ_INPUT). The
 * line on stdout that starts with "pty " gives the slave's path (libsimavr prints a few lines first),
 *   pty /dev/pts/N
 * after which a host opens that path like a serial port (the baud rate is ignored). With TRACE,
 * every write of OCR1A is appended to that file as "<cycle>,<duty>,<dir>" (as in harness.c).
 * The run ends after MAX_S, on SIGTERM/SIGINT, or when the firmware crashes; the last line on
 * stdout is "# end <cycle> <state>".
 * Build: make -C firmware pty (cc ... -lsimavr -lutil).
 */
#define _XOPEN_SOURCE 600
#define _DEFAULT_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <signal.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include <sim_avr.h>
#include <sim_elf.h>
#include <sim_io.h>
#include <sim_irq.h>
#include <avr_uart.h>

#define F_CPU_HZ 16000000ULL
#define ADDR_OCR1AL 0x88
#define ADDR_OCR1AH 0x89
#define ADDR_PORTD 0x2B
#define SLICE_CYCLES 16000ULL /* 1 ms of simulated time between host polls */

static avr_t *avr;
static int master = -1;
static FILE *trace;
static uint8_t ocr_high;
static volatile sig_atomic_t stop;

static void on_signal(int sig) { (void)sig; stop = 1; }

static void on_ocr1ah(struct avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq; (void)param;
  ocr_high = (uint8_t)value;
}

static void on_ocr1al(struct avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq; (void)param;
  if (!trace) return;
  unsigned duty = ((unsigned)ocr_high << 8) | (value & 0xFF);
  unsigned dir = (avr->data[ADDR_PORTD] >> 7) & 1;
  fprintf(trace, "%llu,%u,%u\n", (unsigned long long)avr->cycle, duty, dir);
}

static void on_uart(struct avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq; (void)param;
  uint8_t c = (uint8_t)value;
  /* a host that is not reading yet: drop the byte rather than block the simulation */
  if (write(master, &c, 1) < 0 && errno != EAGAIN && errno != EIO) perror("uart_pty: write");
}

static void unfilter(avr_irq_t *irq) { irq->flags &= ~IRQ_FLAG_FILTERED; }

static double now_s(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return ts.tv_sec + ts.tv_nsec * 1e-9;
}

int main(int argc, char **argv) {
  if (argc < 3 || argc > 4) {
    fprintf(stderr, "usage: %s FIRMWARE.elf MAX_S [TRACE.csv]\n", argv[0]);
    return 2;
  }
  double max_s = atof(argv[2]);
  if (!(max_s > 0)) { fprintf(stderr, "error: MAX_S must be > 0, got %s\n", argv[2]); return 2; }
  if (argc == 4 && !(trace = fopen(argv[3], "w"))) { fprintf(stderr, "error: cannot write %s\n", argv[3]); return 2; }

  elf_firmware_t fw;
  memset(&fw, 0, sizeof(fw));
  if (elf_read_firmware(argv[1], &fw) != 0) { fprintf(stderr, "error: cannot read ELF %s\n", argv[1]); return 2; }
  avr = avr_make_mcu_by_name("atmega328p");
  if (!avr) { fprintf(stderr, "error: simavr has no atmega328p\n"); return 2; }
  avr_init(avr);
  avr->log = LOG_ERROR;
  avr_load_firmware(avr, &fw);
  avr->frequency = F_CPU_HZ;

  master = posix_openpt(O_RDWR | O_NOCTTY);
  if (master < 0 || grantpt(master) != 0 || unlockpt(master) != 0) { perror("uart_pty: posix_openpt"); return 2; }
  const char *slave = ptsname(master);
  if (!slave) { perror("uart_pty: ptsname"); return 2; }
  /* raw line discipline on the slave side: bytes pass unchanged (no echo, no CR/LF mapping) */
  int sfd = open(slave, O_RDWR | O_NOCTTY);
  if (sfd >= 0) {
    struct termios tio;
    if (tcgetattr(sfd, &tio) == 0) { cfmakeraw(&tio); tcsetattr(sfd, TCSANOW, &tio); }
  }
  fcntl(master, F_SETFL, fcntl(master, F_GETFL) | O_NONBLOCK);
  printf("pty %s\n", slave);
  fflush(stdout);

  signal(SIGTERM, on_signal);
  signal(SIGINT, on_signal);

  avr_irq_t *h = avr_iomem_getirq(avr, ADDR_OCR1AH, NULL, AVR_IOMEM_IRQ_ALL);
  avr_irq_t *l = avr_iomem_getirq(avr, ADDR_OCR1AL, NULL, AVR_IOMEM_IRQ_ALL);
  unfilter(h);
  unfilter(l);
  avr_irq_register_notify(h, on_ocr1ah, NULL);
  avr_irq_register_notify(l, on_ocr1al, NULL);

  uint32_t flags = 0;
  avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
  flags &= ~AVR_UART_FLAG_STDIO;
  avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
  avr_irq_t *uart_out = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT);
  avr_irq_t *uart_in = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
  unfilter(uart_out);
  avr_irq_register_notify(uart_out, on_uart, NULL);

  uint64_t end = (uint64_t)(max_s * F_CPU_HZ);
  double t0 = now_s();
  int state = cpu_Running;
  uint64_t next_poll = 0;
  while (avr->cycle < end && !stop) {
    if (avr->cycle >= next_poll) {
      next_poll = avr->cycle + SLICE_CYCLES;
      /* host -> firmware: inject what is waiting (the UART's input FIFO takes 64 bytes) */
      uint8_t buf[64];
      ssize_t n = read(master, buf, sizeof(buf));
      for (ssize_t i = 0; i < n; i++) avr_raise_irq(uart_in, buf[i]);
      /* pace: do not run ahead of the wall clock */
      double ahead = (double)avr->cycle / F_CPU_HZ - (now_s() - t0);
      if (ahead > 0.002) usleep((useconds_t)(ahead * 1e6));
      if (trace) fflush(trace);
    }
    state = avr_run(avr);
    if (state == cpu_Done || state == cpu_Crashed) break;
  }
  if (trace) fclose(trace);
  printf("# end %llu %d\n", (unsigned long long)avr->cycle, state);
  fflush(stdout);
  if (sfd >= 0) close(sfd);
  close(master);
  return state == cpu_Crashed ? 1 : 0;
}
