/*
 * uno_pty.c - run an Uno (ATmega328P, 16 MHz) firmware ELF in simavr with its UART on a pty.
 *
 *   uno_pty FIRMWARE.elf
 *
 * Prints "PTY <path>" (the serial port the host opens), then waits for one line on stdin
 * before the CPU starts: the host opens the port first, as when DTR resets a real Uno, and
 * sees the boot banner. While running it paces the simulated clock to the wall clock (so the
 * host's timeouts mean what they do on the robot and an idle loop() does not take a whole
 * core), and prints "PULSE <us> <period_us>" each time the pulse on pin 9 (PB1, OC1A)
 * changes (from the Timer1 registers, see pulse()). Stops on SIGTERM/SIGINT, or
 * when the firmware crashes or stops (exit 1).
 *
 * Build: cc -O2 -I/usr/include/simavr uno_pty.c -lsimavrparts -lsimavr -lpthread
 * (tests/test_firmware.py does it; Debian: libsimavr-dev).
 */
#include <signal.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include <simavr/avr_ioport.h>
#include <simavr/parts/uart_pty.h>
#include <simavr/sim_avr.h>
#include <simavr/sim_elf.h>

static const uint32_t FREQUENCY = 16000000;
static volatile sig_atomic_t stop;

static void onSignal(int signum) { (void)signum; stop = 1; }

static double wallNow(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return ts.tv_sec + ts.tv_nsec * 1e-9;
}

/* ATmega328P data-space addresses of the Timer1 registers (datasheet, register summary). */
enum { TCCR1A_ = 0x80, TCCR1B_ = 0x81, ICR1L_ = 0x86, OCR1AL_ = 0x88, DDRB_ = 0x24 };

static uint16_t reg16(avr_t *avr, int low) { return avr->data[low] | (avr->data[low + 1] << 8); }

/* The pulse OC1A (pin 9 = PB1) carries by the datasheet: fast PWM mode 14 (TOP = ICR1),
 * non-inverting (COM1A1), pin an output: high for OCR1A + 1 timer ticks of each TOP + 1.
 * Read from the registers because simavr 1.6 stops driving the pin after an OCR1A write in
 * this mode (the registers stay right). 0 when no pulse is on the pin. */
static void pulse(avr_t *avr, uint32_t *width_us, uint32_t *period_us) {
  uint8_t a = avr->data[TCCR1A_], b = avr->data[TCCR1B_];
  static const uint16_t prescale[8] = {0, 1, 8, 64, 256, 1024, 0, 0};
  int mode = (a & 3) | ((b >> 1) & 0x0C);
  uint16_t div = prescale[b & 7];
  *width_us = *period_us = 0;
  if (mode != 14 || !(a & 0x80) || (a & 0x40) || !div || !(avr->data[DDRB_] & 0x02)) return;
  double tick_us = div * 1e6 / FREQUENCY;
  *width_us = (uint32_t)((reg16(avr, OCR1AL_) + 1) * tick_us + 0.5);
  *period_us = (uint32_t)((reg16(avr, ICR1L_) + 1) * tick_us + 0.5);
}

int main(int argc, char **argv) {
  if (argc != 2) {
    fprintf(stderr, "usage: %s FIRMWARE.elf\n", argv[0]);
    return 2;
  }
  elf_firmware_t firmware;
  memset(&firmware, 0, sizeof(firmware));
  if (elf_read_firmware(argv[1], &firmware) != 0) {
    fprintf(stderr, "uno_pty: cannot read %s\n", argv[1]);
    return 2;
  }
  avr_t *avr = avr_make_mcu_by_name("atmega328p");
  if (!avr) {
    fprintf(stderr, "uno_pty: simavr has no atmega328p\n");
    return 2;
  }
  avr_init(avr);
  avr->frequency = FREQUENCY;
  avr_load_firmware(avr, &firmware);
  avr->frequency = FREQUENCY;  /* an ELF without a .mmcu section leaves 0 */

  uart_pty_t uart;
  uart_pty_init(avr, &uart);
  uart_pty_connect(&uart, '0');

  signal(SIGTERM, onSignal);
  signal(SIGINT, onSignal);
  printf("PTY %s\n", uart.pty.slavename);
  fflush(stdout);
  char go[16];
  if (!fgets(go, sizeof(go), stdin)) return 0;

  double wallStart = wallNow();
  int state = cpu_Running;
  uint64_t nextCheck = 0;
  uint32_t shownWidth = 0, shownPeriod = 0;
  while (!stop) {
    state = avr_run(avr);
    if (state == cpu_Done || state == cpu_Crashed) break;
    if (avr->cycle < nextCheck) continue;
    nextCheck = avr->cycle + FREQUENCY / 1000;  /* every 1 ms of simulated time */
    uint32_t width, period;
    pulse(avr, &width, &period);
    if (width != shownWidth || period != shownPeriod) {
      shownWidth = width;
      shownPeriod = period;
      printf("PULSE %u %u\n", width, period);
      fflush(stdout);
    }
    double ahead = (double)avr->cycle / FREQUENCY - (wallNow() - wallStart);
    if (ahead > 0.0005) usleep((useconds_t)(ahead * 1e6));
  }
  /* no uart_pty_stop(): it signals its thread with SIGINT, which our handler swallows, and
   * then waits for it forever; the process exit closes the pty */
  if (state == cpu_Done || state == cpu_Crashed) {
    fprintf(stderr, "uno_pty: the firmware %s\n", state == cpu_Crashed ? "crashed" : "stopped");
    _exit(1);
  }
  _exit(0);
}
