/* harness -- run the unmodified catapult_player ELF in libsimavr and log what it drives.
 *
 *   harness FIRMWARE.elf SIM_MS [AT_MS:LINE ...]
 *
 * Simulates an ATmega328P at 16 MHz for SIM_MS ms of simulated time. Each AT_MS:LINE argument
 * sends LINE plus '\n' to UART0 (UART_IRQ_INPUT) once the simulated time reaches AT_MS ms.
 * Output on stdout, one record per line:
 *   <cycle>,<duty>,<dir>     every write of OCR1A (on the write of OCR1AL, 0x88, which latches the
 *                            16-bit value; OCR1AH, 0x89, is written first), duty = OCR1A as
 *                            written (unsigned), dir = PD7 of PORTD at that moment; every write is
 *                            logged, also when the value repeats
 *   # send <cycle> <line>    a line injected into UART0
 *   # uart <cycle> <line>    a line the firmware printed on UART0 (cycle of its '\n')
 *   # isr <n> <mean> <max> <first> <last>
 *                            TIMER2_COMPA (vector 7) runs: count, mean and max cycles from entry
 *                            to RETI, cycle of the first and last entry
 *   # end <cycle> <state>    end of the run and simavr's cpu state
 * simavr 1.6 does not simulate the PWM pin waveform; this is a register-level trace.
 * Build: make -C firmware sim (cc ... -lsimavr).
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <stdint.h>

#include <sim_avr.h>
#include <sim_elf.h>
#include <sim_io.h>
#include <sim_irq.h>
#include <sim_interrupts.h>
#include <avr_uart.h>

#define F_CPU_HZ 16000000UL
#define ADDR_OCR1AL 0x88
#define ADDR_OCR1AH 0x89
#define ADDR_PORTD 0x2B
#define TIMER2_COMPA_VECTOR 7

static avr_t *avr;
static uint8_t ocr_high;
static char uart_line[512];
static size_t uart_len;

static uint64_t isr_n, isr_sum, isr_max, isr_first, isr_last, isr_entry;

static void on_ocr1ah(struct avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq; (void)param;
  ocr_high = (uint8_t)value;
}

static void on_ocr1al(struct avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq; (void)param;
  unsigned duty = ((unsigned)ocr_high << 8) | (value & 0xFF);
  unsigned dir = (avr->data[ADDR_PORTD] >> 7) & 1;
  printf("%llu,%u,%u\n", (unsigned long long)avr->cycle, duty, dir);
}

static void on_uart(struct avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq; (void)param;
  char c = (char)value;
  if (c == '\n') {
    uart_line[uart_len] = '\0';
    if (uart_len && uart_line[uart_len - 1] == '\r') uart_line[uart_len - 1] = '\0';
    printf("# uart %llu %s\n", (unsigned long long)avr->cycle, uart_line);
    uart_len = 0;
  } else if (uart_len < sizeof(uart_line) - 1) {
    uart_line[uart_len++] = c;
  }
}

static void on_isr_running(struct avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq; (void)param;
  if (value) {
    isr_entry = avr->cycle;
    if (!isr_n) isr_first = avr->cycle;
    isr_last = avr->cycle;
  } else if (isr_entry) {
    uint64_t d = avr->cycle - isr_entry;
    isr_n++;
    isr_sum += d;
    if (d > isr_max) isr_max = d;
    isr_entry = 0;
  }
}

/* The IRQs of the I/O modules are filtered (no notification when the value repeats); the harness
 * must see every write, so it clears the flag on the ones it listens to. */
static void unfilter(avr_irq_t *irq) { irq->flags &= ~IRQ_FLAG_FILTERED; }

typedef struct { uint64_t cycle; const char *text; int sent; } send_t;

int main(int argc, char **argv) {
  if (argc < 3) {
    fprintf(stderr, "usage: %s FIRMWARE.elf SIM_MS [AT_MS:LINE ...]\n", argv[0]);
    return 2;
  }
  double sim_ms = atof(argv[2]);
  if (!(sim_ms > 0)) { fprintf(stderr, "error: SIM_MS must be > 0, got %s\n", argv[2]); return 2; }
  int nsend = argc - 3;
  send_t *sends = calloc(nsend > 0 ? nsend : 1, sizeof(send_t));
  for (int i = 0; i < nsend; i++) {
    char *colon = strchr(argv[3 + i], ':');
    if (!colon) { fprintf(stderr, "error: expected AT_MS:LINE, got %s\n", argv[3 + i]); return 2; }
    *colon = '\0';
    sends[i].cycle = (uint64_t)(atof(argv[3 + i]) * (F_CPU_HZ / 1000));
    sends[i].text = colon + 1;
  }

  elf_firmware_t fw;
  memset(&fw, 0, sizeof(fw));
  if (elf_read_firmware(argv[1], &fw) != 0) { fprintf(stderr, "error: cannot read ELF %s\n", argv[1]); return 2; }
  avr = avr_make_mcu_by_name("atmega328p");
  if (!avr) { fprintf(stderr, "error: simavr has no atmega328p\n"); return 2; }
  avr_init(avr);
  avr->log = LOG_ERROR;
  avr_load_firmware(avr, &fw);
  avr->frequency = F_CPU_HZ;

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

  avr_irq_t *vec = avr_get_interrupt_irq(avr, TIMER2_COMPA_VECTOR);
  if (vec) {
    unfilter(vec + AVR_INT_IRQ_RUNNING);
    avr_irq_register_notify(vec + AVR_INT_IRQ_RUNNING, on_isr_running, NULL);
  }

  uint64_t end = (uint64_t)(sim_ms * (F_CPU_HZ / 1000.0));
  int state = cpu_Running;
  while (avr->cycle < end) {
    for (int i = 0; i < nsend; i++) {
      if (!sends[i].sent && avr->cycle >= sends[i].cycle) {
        printf("# send %llu %s\n", (unsigned long long)avr->cycle, sends[i].text);
        for (const char *p = sends[i].text; *p; p++) avr_raise_irq(uart_in, (uint8_t)*p);
        avr_raise_irq(uart_in, '\n');
        sends[i].sent = 1;
      }
    }
    state = avr_run(avr);
    if (state == cpu_Done || state == cpu_Crashed) break;
  }
  printf("# isr %llu %.2f %llu %llu %llu\n", (unsigned long long)isr_n, isr_n ? (double)isr_sum / isr_n : 0.0,
         (unsigned long long)isr_max, (unsigned long long)isr_first, (unsigned long long)isr_last);
  printf("# end %llu %d\n", (unsigned long long)avr->cycle, state);
  free(sends);
  return state == cpu_Crashed ? 1 : 0;
}
