/*
 * robbit_servo.ino - Robbit brake servo on an Arduino (Uno or compatible), version 1.0.
 *
 * Drives the Parallax Standard Servo that pushes the brake plate into the flywheel's pin gap,
 * on commands from the host (robbit_control/servo_link.py) over USB serial.
 *
 * Link: 115200 baud 8N1, ASCII, one command per line ending in '\n' ('\r' ignored), at most
 * 31 characters. Every command carries a sequence number seq (0..255) and gets exactly one
 * reply line:
 *
 *   host -> Arduino                  Arduino -> host
 *   B <seq> <0|1>  release / engage  OK <seq> <state> <pulse_us> <t_ms>
 *   W <seq> <us>   raw pulse [us]    ERR <seq> <code>      (seq is '-' if it was unreadable)
 *   P <seq>        ping              READY robbit-brake <version> <pulse_min> <pulse_max>
 *   Q <seq>        query                                   (once, at boot)
 *
 *   state: E engaged, R released, U a W pulse that is neither width
 *   t_ms:  millis() when the command was applied
 *   code:  BADCMD (unknown letter), BADARG (missing/extra/invalid argument),
 *          BADSEQ (seq missing or > 255), OVERFLOW (line longer than 31 characters)
 *   W clamps to [PULSE_MIN_US, PULSE_MAX_US] and replies with the clamped width.
 *
 * Boot: opening the port toggles DTR, which resets an Uno; setup() moves the servo to the
 * safe state (released) and prints READY. The host waits for READY, not for a fixed time.
 *
 * The loop never blocks: no delay(), no Serial.parseInt()/readString() (they wait up to
 * Serial.setTimeout(), 1000 ms by default). Bytes are collected as they arrive; a complete
 * line is parsed and answered in the same loop() pass.
 *
 * Pulse: Timer1 makes it in hardware on OC1A (pin 9 of an Uno/ATmega328P), fast PWM with a
 * 20 ms frame (TOP = ICR1) and 0.5 us steps at 16 MHz; OCR1A is double-buffered, so a new
 * width takes effect at the next servo frame and a pulse is never cut. No library is needed
 * (the Servo library makes the same pulse from a Timer1 interrupt, with jitter from the
 * serial interrupt, and is not in Debian's arduino-core-avr): the sketch builds with the
 * Arduino AVR core alone (tests/test_firmware.py builds it and runs it in simavr).
 *
 * Calibrate ENGAGE_US / RELEASE_US on the robot (docs/hardware.md); the width is clamped to
 * PULSE_MIN_US..PULSE_MAX_US, inside what a Parallax servo takes.
 * The same grammar is emulated by robbit_sim/emulators/arduino_emulator.py.
 */

#include <Arduino.h>

static const char VERSION[] = "1.0";
static const uint8_t SERVO_PIN = 9;
static const int PULSE_MIN_US = 1000;   // Parallax nominal range 1.0-2.0 ms
static const int PULSE_MAX_US = 2000;
static const int ENGAGE_US = 1900;      // plate in the pin gap (calibrate)
static const int RELEASE_US = 1100;     // plate clear of the pins (calibrate); the safe state
static const uint8_t LINE_MAX = 31;
static const uint16_t TICKS_PER_US = F_CPU / 8000000UL;  // Timer1 prescaler 8
static const uint16_t FRAME_US = 20000;                   // servo frame (50 Hz)

char line[LINE_MAX + 1];
uint8_t lineLength = 0;
bool lineOverflow = false;
int pulseUs = RELEASE_US;

static char stateLetter() {
  if (pulseUs == ENGAGE_US) return 'E';
  if (pulseUs == RELEASE_US) return 'R';
  return 'U';
}

static void setPulse(int us) {
  if (us < PULSE_MIN_US) us = PULSE_MIN_US;
  if (us > PULSE_MAX_US) us = PULSE_MAX_US;
  pulseUs = us;
  // high for OCR1A + 1 ticks; a 16-bit write, taken over at the start of the next frame
  OCR1A = (uint16_t)us * TICKS_PER_US - 1;
}

// Timer1 fast PWM (mode 14, TOP = ICR1), non-inverting on OC1A = pin 9, prescaler 8.
static void servoBegin() {
  setPulse(RELEASE_US);                 // the width is set before the output is enabled
  ICR1 = FRAME_US * TICKS_PER_US - 1;
  TCCR1A = _BV(COM1A1) | _BV(WGM11);
  TCCR1B = _BV(WGM13) | _BV(WGM12) | _BV(CS11);
  pinMode(SERVO_PIN, OUTPUT);
}

// Parse a decimal number of at most 5 digits; false if the token is not one.
static bool parseNumber(const char *token, long *value) {
  if (token == NULL || *token == '\0') return false;
  long result = 0;
  uint8_t digits = 0;
  for (const char *p = token; *p; ++p) {
    if (*p < '0' || *p > '9' || ++digits > 5) return false;
    result = result * 10 + (*p - '0');
  }
  *value = result;
  return true;
}

static void replyOk(long seq) {
  Serial.print(F("OK "));
  Serial.print(seq);
  Serial.print(' ');
  Serial.print(stateLetter());
  Serial.print(' ');
  Serial.print(pulseUs);
  Serial.print(' ');
  Serial.println(millis());
}

static void replyErr(long seq, const __FlashStringHelper *code) {
  Serial.print(F("ERR "));
  if (seq < 0) Serial.print('-'); else Serial.print(seq);
  Serial.print(' ');
  Serial.println(code);
}

static void handleLine(char *text) {
  char *verb = strtok(text, " ");
  char *seqToken = strtok(NULL, " ");
  long seq;
  if (verb == NULL || !parseNumber(seqToken, &seq) || seq > 255) {
    replyErr(-1, F("BADSEQ"));
    return;
  }
  char *arg = strtok(NULL, " ");
  char *extra = strtok(NULL, " ");
  long value = 0;
  bool hasValue = parseNumber(arg, &value);
  if (strlen(verb) != 1) {
    replyErr(seq, F("BADCMD"));
    return;
  }
  switch (verb[0]) {
    case 'B':
      if (!hasValue || extra != NULL || value > 1) { replyErr(seq, F("BADARG")); return; }
      setPulse(value ? ENGAGE_US : RELEASE_US);
      break;
    case 'W':
      if (!hasValue || extra != NULL) { replyErr(seq, F("BADARG")); return; }
      setPulse((int)min(value, 30000L));
      break;
    case 'P':
    case 'Q':
      if (arg != NULL) { replyErr(seq, F("BADARG")); return; }
      break;
    default:
      replyErr(seq, F("BADCMD"));
      return;
  }
  replyOk(seq);
}

void setup() {
  servoBegin();                         // safe state (released) before anything else
  Serial.begin(115200);
  Serial.print(F("READY robbit-brake "));
  Serial.print(VERSION);
  Serial.print(' ');
  Serial.print(PULSE_MIN_US);
  Serial.print(' ');
  Serial.println(PULSE_MAX_US);
}

void loop() {
  while (Serial.available() > 0) {      // only what has arrived: never waits
    char c = (char)Serial.read();
    if (c == '\r') continue;
    if (c == '\n') {
      if (lineOverflow) {
        replyErr(-1, F("OVERFLOW"));
      } else {
        line[lineLength] = '\0';
        handleLine(line);
      }
      lineLength = 0;
      lineOverflow = false;
    } else if (lineLength < LINE_MAX) {
      line[lineLength++] = c;
    } else {
      lineOverflow = true;
    }
  }
}
