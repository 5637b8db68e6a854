/* catapult_player -- plays launch force profiles from profiles.h on an Arduino Uno with a
 * Pololu DRV8835 shield (PHASE/ENABLE mode): M1PWM = pin 9 = OC1A/PB1 (ENABLE), M1DIR = pin 7 = PD7.
 *
 * Timing: Timer1 fast PWM (mode 14, clk/1, TOP = ICR1 = PROFILES_PWM_TOP) drives ENABLE;
 * Timer2 CTC at clk/8 interrupts every PROFILES_TICK_US (320 cycles at 20 us) and writes one duty
 * per tick, linearly interpolated between knots in Q16 fixed point, with no division:
 *   at knot j:      acc = c[j] << 16, slope = (c[j+1] - c[j]) * RECIP,  RECIP = round(65536 / T)
 *   other ticks:    acc += slope
 *   duty written:   (acc + 0x8000) >> 16, clamped to +-PROFILES_COUNT_MAX
 * The last knot is written at tick (K-1)*T and the brake (duty 0) at tick (K-1)*T + 1.
 * learned/firmware_model.py models this bit for bit; tests/test_firmware.py checks it in simavr.
 *
 * Duty 0 = brake: OC1A is disconnected and PB1 held low (OCR1A = 0 would still give a one-clock
 * spike per period in fast PWM). Negative duty: DIR high, |duty| to OCR1A.
 *
 * Serial, 115200 baud, one command per line (LF or CR LF):
 *   ?                         -> "profiles v=<ver> n=<count> k=<knots> hash=<hash> crc=<ok|bad> table=<crc16>
 *                                 key=<launch|landing>"  (one line; <crc16>: the CRC the board computed over
 *                                its table, 4 hex digits; key: what the table's targets were chosen by)
 *   p <index>                 -> "play <i>", the profile, "done <i>"
 *   n <omega_crad_s> <t_10us> -> plays the profile with the nearest launch target (as p)
 *   L <range_mm> <t_10us>     -> landing-keyed tables: plays the profile with the nearest landing target
 *                                (range from the knee in mm, arrival time from the command start in 10 us,
 *                                at most 999999; distance (10 * d_range_mm)^2 + d_t^2: 1 cm weighs as 1 ms)
 *   anything else             -> "err <reason>"
 * Do not send while a profile plays (0.2 s): the RX interrupt would add jitter.
 */
#include <Arduino.h>
#include <util/crc16.h>
#include <avr/pgmspace.h>
#include "profiles.h"

#if PROFILES_FORMAT_VERSION != 1
#error "profiles.h: unsupported PROFILES_FORMAT_VERSION"
#endif
#ifndef PROFILES_KEY
#define PROFILES_KEY 0                  /* headers from before the key: launch targets */
#endif
#if PROFILES_KEY != 0 && PROFILES_KEY != 1
#error "profiles.h: PROFILES_KEY must be 0 (launch) or 1 (landing)"
#endif
#if PROFILES_TICK_US < 1 || PROFILES_TICK_US > 127
#error "profiles.h: PROFILES_TICK_US must be 1..127 (Timer2 CTC at clk/8)"
#endif
#if PROFILES_TICKS_PER_KNOT * PROFILES_TICK_US != PROFILES_KNOT_DT_US
#error "profiles.h: PROFILES_KNOT_DT_US is not PROFILES_TICKS_PER_KNOT * PROFILES_TICK_US"
#endif
#if PROFILES_COUNT_MAX > PROFILES_PWM_TOP
#error "profiles.h: PROFILES_COUNT_MAX exceeds PROFILES_PWM_TOP"
#endif
#if PROFILES_KNOTS < 2 || PROFILES_KNOTS > 255
#error "profiles.h: PROFILES_KNOTS must be 2..255"
#endif

#define RECIP_Q16 ((65536UL + PROFILES_TICKS_PER_KNOT / 2) / PROFILES_TICKS_PER_KNOT)
#define DIR_BIT (1 << PD7)   /* pin 7, M1DIR */
#define PWM_BIT (1 << PB1)   /* pin 9, M1PWM = OC1A */
#define TCCR1A_OFF (1 << WGM11)                    /* fast PWM mode 14, OC1A disconnected */
#define TCCR1A_ON ((1 << WGM11) | (1 << COM1A1))   /* fast PWM mode 14, OC1A non-inverting */

#if PROFILES_BITS == 8
#define READ_COUNT(p) ((int16_t)(int8_t)pgm_read_byte(p))
#else
#define READ_COUNT(p) ((int16_t)pgm_read_word(p))
#endif
#if PROFILES_TICKS_PER_KNOT <= 255
typedef uint8_t tick_t;
#else
typedef uint16_t tick_t;
#endif

enum { ST_IDLE = 0, ST_PLAY, ST_LAST, ST_BRAKE };

static volatile uint8_t g_state = ST_IDLE;
static const profile_count_t *g_next;  /* PROGMEM address of the next knot to load */
static int32_t g_acc;                  /* Q16 accumulator */
static int32_t g_slope;                /* Q16 increment per tick */
static int16_t g_c1;                   /* knot at the end of the current segment */
static int16_t g_duty;                 /* duty to write at the next tick */
static tick_t g_ticks;                 /* ticks left in the current segment */
static uint8_t g_segs;                 /* segments left, including the current one */
static bool g_crc_ok;
static uint16_t g_crc;

static inline int16_t clamp_count(int16_t d) {
  if (d > PROFILES_COUNT_MAX) return PROFILES_COUNT_MAX;
  if (d < -PROFILES_COUNT_MAX) return -PROFILES_COUNT_MAX;
  return d;
}

/* Write one signed duty to the bridge: DIR first, then OCR1A (always written, also for 0). */
static inline void drive(int16_t d) {
  if (d == 0) {
    TCCR1A = TCCR1A_OFF;   /* pin follows PORTB1 = 0: ENABLE low = brake */
    PORTD &= ~DIR_BIT;
    OCR1A = 0;
  } else {
    uint16_t mag;
    if (d < 0) {
      PORTD |= DIR_BIT;
      mag = (uint16_t)(-d);
    } else {
      PORTD &= ~DIR_BIT;
      mag = (uint16_t)d;
    }
    OCR1A = mag;
    TCCR1A = TCCR1A_ON;
  }
}

ISR(TIMER2_COMPA_vect) {
  drive(g_duty);
  uint8_t st = g_state;
  if (st == ST_PLAY) {
    if (--g_ticks == 0) {               /* reached the next knot: resync exactly */
      int16_t c0 = g_c1;
      g_acc = (int32_t)c0 << 16;
      g_duty = clamp_count(c0);
      if (--g_segs == 0) {
        g_state = ST_LAST;              /* next tick writes this last knot, then brake */
        return;
      }
      g_c1 = READ_COUNT(g_next);
      g_next++;
      g_slope = (int32_t)(g_c1 - c0) * (int32_t)RECIP_Q16;
      g_ticks = PROFILES_TICKS_PER_KNOT;
    } else {
      int32_t a = g_acc + g_slope;
      g_acc = a;
      g_duty = clamp_count((int16_t)((uint32_t)(a + 0x8000L) >> 16));
    }
  } else if (st == ST_LAST) {
    g_duty = 0;
    g_state = ST_BRAKE;
  } else {                              /* ST_BRAKE: the brake was just written; stop */
    TIMSK2 = 0;
    g_state = ST_IDLE;
  }
}

static void timers_init(void) {
  PORTB &= ~PWM_BIT;
  DDRB |= PWM_BIT;
  PORTD &= ~DIR_BIT;
  DDRD |= DIR_BIT;
  TCCR1B = 0;
  TCCR1A = TCCR1A_OFF;
  ICR1 = PROFILES_PWM_TOP;
  OCR1A = 0;
  TCNT1 = 0;
  TCCR1B = (1 << WGM13) | (1 << WGM12) | (1 << CS10);  /* fast PWM, TOP = ICR1, clk/1 */
  TIMSK2 = 0;
  TCCR2B = 0;
  TCCR2A = (1 << WGM21);                                /* CTC, TOP = OCR2A */
  OCR2A = 2 * PROFILES_TICK_US - 1;                     /* clk/8 at 16 MHz: 2 counts per us */
}

static uint16_t table_crc(void) {
  uint16_t crc = 0xFFFF;  /* _crc_xmodem_update from 0xFFFF = CRC-16/CCITT-FALSE */
  const uint8_t *p = (const uint8_t *)PROFILES_TABLE;
  for (uint16_t i = 0; i < (uint16_t)sizeof(PROFILES_TABLE); i++) crc = _crc_xmodem_update(crc, pgm_read_byte(p + i));
  return crc;
}

static void print_hex4(uint16_t v) {
  for (int8_t shift = 12; shift >= 0; shift -= 4) {
    uint8_t d = (v >> shift) & 0xF;
    Serial.print((char)(d < 10 ? '0' + d : 'a' + d - 10));
  }
}

static void play(uint16_t index) {
  Serial.print(F("play "));
  Serial.println(index);
  Serial.flush();                      /* no TX interrupts during playback */
  const profile_count_t *row = PROFILES_TABLE[index];
  uint8_t timsk0 = TIMSK0;
  TIMSK0 = 0;                          /* no millis() interrupt: it would add ~90 cycles of jitter */
  int16_t c0 = READ_COUNT(row);
  g_c1 = READ_COUNT(row + 1);
  g_next = row + 2;
  g_acc = (int32_t)c0 << 16;
  g_slope = (int32_t)(g_c1 - c0) * (int32_t)RECIP_Q16;
  g_duty = clamp_count(c0);
  g_ticks = PROFILES_TICKS_PER_KNOT;
  g_segs = PROFILES_KNOTS - 1;
  g_state = ST_PLAY;
  __asm__ __volatile__("" ::: "memory");  /* every store above happens before the timer starts */
  TCNT2 = 0;
  TIFR2 = (1 << OCF2A);
  TIMSK2 = (1 << OCIE2A);
  TCCR2B = (1 << CS21);                /* start: clk/8; first write one tick from now */
  while (g_state != ST_IDLE) {
  }
  TCCR2B = 0;
  TIMSK0 = timsk0;
  Serial.print(F("done "));
  Serial.println(index);
}

static uint16_t nearest(int32_t omega, int32_t t) {
  uint16_t best = 0;
  uint64_t best_d = UINT64_MAX;
  for (uint16_t i = 0; i < PROFILES_COUNT; i++) {
    int32_t dw = omega - (int16_t)pgm_read_word(&PROFILES_TARGET_OMEGA_CRAD_S[i]);
    int32_t dt = t - (int32_t)pgm_read_word(&PROFILES_TARGET_T_10US[i]);
    uint32_t aw = (uint32_t)(dw < 0 ? -dw : dw), at = (uint32_t)(dt < 0 ? -dt : dt);  /* <= 65535 each */
    uint64_t d = (uint64_t)(aw * aw) + (uint64_t)(at * at);
    if (d < best_d) {
      best_d = d;
      best = i;
    }
  }
  return best;
}

#if PROFILES_KEY == 1
/* The profile whose landing target is nearest: (10 * d_range_mm)^2 + d_t_10us^2, ties to the lowest index. */
static uint16_t nearest_landing(int32_t range_mm, int32_t t) {
  uint16_t best = 0;
  uint64_t best_d = UINT64_MAX;
  for (uint16_t i = 0; i < PROFILES_COUNT; i++) {
    int32_t dr = 10 * (range_mm - (int32_t)pgm_read_word(&PROFILES_TARGET_RANGE_MM[i]));  /* |.| <= 655350 */
    int32_t dt = t - (int32_t)pgm_read_dword(&PROFILES_TARGET_T_ARRIVAL_10US[i]);          /* |.| <= 999999 */
    uint32_t ar = (uint32_t)(dr < 0 ? -dr : dr), at = (uint32_t)(dt < 0 ? -dt : dt);
    uint64_t d = (uint64_t)ar * ar + (uint64_t)at * at;
    if (d < best_d) {
      best_d = d;
      best = i;
    }
  }
  return best;
}
#endif

/* Parse a signed decimal integer (at most 6 digits) after optional spaces; false if none. */
static bool parse_int(const char **s, int32_t *out) {
  const char *p = *s;
  while (*p == ' ') p++;
  bool neg = false;
  if (*p == '-' || *p == '+') neg = (*p++ == '-');
  if (*p < '0' || *p > '9') return false;
  int32_t v = 0;
  uint8_t n = 0;
  while (*p >= '0' && *p <= '9') {
    if (++n > 6) return false;
    v = v * 10 + (*p++ - '0');
  }
  if (*p != ' ' && *p != '\0') return false;
  *out = neg ? -v : v;
  *s = p;
  return true;
}

static bool at_end(const char *p) {
  while (*p == ' ') p++;
  return *p == '\0';
}

static void print_info(void) {
  Serial.print(F("profiles v="));
  Serial.print(PROFILES_FORMAT_VERSION);
  Serial.print(F(" n="));
  Serial.print(PROFILES_COUNT);
  Serial.print(F(" k="));
  Serial.print(PROFILES_KNOTS);
  Serial.print(F(" hash=" PROFILES_MODEL_HASH " crc="));
  Serial.print(g_crc_ok ? F("ok") : F("bad"));
  Serial.print(F(" table="));
  print_hex4(g_crc);
  Serial.println(PROFILES_KEY == 1 ? F(" key=landing") : F(" key=launch"));
}

static void command(const char *line) {
  const char *p = line;
  while (*p == ' ') p++;
  if (*p == '\0') return;              /* empty line: ignore */
  char cmd = *p++;
  if (cmd == '?') {
    if (!at_end(p)) { Serial.println(F("err ? takes no arguments")); return; }
    print_info();
    return;
  }
  if ((cmd != 'p' && cmd != 'n' && cmd != 'L') || (*p != ' ' && *p != '\0')) {
    Serial.println(F("err unknown command (use ?, p <index>, n <omega_crad_s> <t_10us>, L <range_mm> <t_10us>)"));
    return;
  }
  int32_t a, b;
  if (cmd == 'p') {
    if (!parse_int(&p, &a) || !at_end(p)) { Serial.println(F("err p: expected one integer index")); return; }
    if (a < 0 || a >= PROFILES_COUNT) { Serial.println(F("err p: index out of range")); return; }
  } else if (cmd == 'n') {
    if (!parse_int(&p, &a) || !parse_int(&p, &b) || !at_end(p)) { Serial.println(F("err n: expected two integers <omega_crad_s> <t_10us>")); return; }
    if (a < -32768 || a > 32767 || b < 0 || b > 65535) { Serial.println(F("err n: target out of range")); return; }
  } else {
#if PROFILES_KEY == 1
    if (!parse_int(&p, &a) || !parse_int(&p, &b) || !at_end(p)) { Serial.println(F("err L: expected two integers <range_mm> <t_10us>")); return; }
    if (a < 0 || a > 65535 || b < 0) { Serial.println(F("err L: target out of range")); return; }
#else
    Serial.println(F("err L: the table is keyed by launch targets (use n)"));
    return;
#endif
  }
  if (!g_crc_ok) { Serial.println(F("err crc mismatch: table corrupt, refusing to play")); return; }
#if PROFILES_KEY == 1
  if (cmd == 'L') { play(nearest_landing(a, b)); return; }
#endif
  play(cmd == 'p' ? (uint16_t)a : nearest(a, b));
}

#define LINE_MAX 32
static char g_line[LINE_MAX + 1];
static uint8_t g_len;
static bool g_overflow;

void setup() {
  timers_init();
  drive(0);
  Serial.begin(115200);
  g_crc = table_crc();
  g_crc_ok = g_crc == (uint16_t)PROFILES_CRC16;
  print_info();
}

void loop() {
  while (Serial.available() > 0) {
    char ch = (char)Serial.read();
    if (ch == '\r') continue;
    if (ch == '\n') {
      if (g_overflow) Serial.println(F("err line too long"));
      else {
        g_line[g_len] = '\0';
        command(g_line);
      }
      g_len = 0;
      g_overflow = false;
    } else if (g_len < LINE_MAX) {
      g_line[g_len++] = ch;
    } else {
      g_overflow = true;
    }
  }
}
