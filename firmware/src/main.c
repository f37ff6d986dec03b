/* Slimdog's firmware for an Arduino Mega 2560 (ATmega2560 at 16 MHz): the device side of
 * docs/PROTOCOL.md. Plain avr-libc, no Arduino core (firmware/README.md says why).
 *
 * One foreground loop, never blocking, polled as fast as it runs (about 23 us a turn, see
 * docs/ARCHITECTURE.md "Firmware"); three interrupts: UART receive, UART transmit, timer 1
 * overflow (the clock).
 *
 *   loop:  reset the AVR watchdog
 *          drain the receive ring into the frame decoder; act on each frame, queue its answer
 *          command watchdog: 100 ms without a command while enabled -> limp, WATCHDOG flag
 *          servo outputs: connect or disconnect the timers' compare outputs (glitch-free window)
 *          one step of the MPU6050's TWI transaction (or of the bus recovery after a timeout)
 *          one bit of the HX711's read-out
 *
 * Servo pulses are made by the hardware: timers 1, 3, 4 and 5 in fast PWM (mode 14, TOP in ICRn,
 * 0.5 us ticks), three compare outputs each, so every pulse is cycle-exact whatever the loop does. */

#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/wdt.h>
#include <stdint.h>
#include <util/atomic.h>

#include "config.h" /* generated from config/slimdog.toml by the build */
#include "wire.h"

#define SERVO_COUNT 12u
#define FIRMWARE_VERSION 0x0102u

/* ---------------------------------------------------------------- the AVR watchdog */

/* After a watchdog reset the watchdog stays on at its shortest timeout: turn it off before
 * anything else, or the start-up would reset again. MCUSR says why the chip reset (bit 0
 * power-on, 1 external, 2 brown-out, 3 watchdog, 4 JTAG): kept for the HelloAck. (The Mega's
 * stock stk500v2 bootloader reads and clears MCUSR before it starts the firmware: with it the
 * firmware reads 0, "unknown".) */
uint8_t reset_cause __attribute__((section(".noinit")));
void early_wdt_off(void) __attribute__((naked, used, section(".init3")));
void early_wdt_off(void) {
    reset_cause = MCUSR;
    MCUSR = 0;
    wdt_disable();
}

/* ---------------------------------------------------------------- clock */

/* Timer 1 overflows once a servo period; its ticks are 0.5 us. */
#define TICKS_PER_US 2u
static volatile uint32_t clock_base_us;

ISR(TIMER1_OVF_vect) { clock_base_us += CFG_SERVO_PERIOD_TICKS / TICKS_PER_US; }

/* Microseconds since start (wraps after 2^32 us). */
static uint32_t now_us(void) {
    uint32_t base;
    uint16_t tcnt;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
        base = clock_base_us;
        tcnt = TCNT1;
        /* An overflow not yet serviced: the counter has wrapped but the base not moved. */
        if ((TIFR1 & _BV(TOV1)) && tcnt < CFG_SERVO_PERIOD_TICKS / 2) {
            base += CFG_SERVO_PERIOD_TICKS / TICKS_PER_US;
        }
    }
    return base + tcnt / TICKS_PER_US;
}

/* ---------------------------------------------------------------- UART 0 */

#define RX_RING 128u /* two and a half loops' worth at 200 Hz; a power of two */
#define TX_RING 128u
static volatile uint8_t rx_buf[RX_RING];
static volatile uint8_t rx_head, rx_tail;
static volatile uint8_t rx_lost; /* a byte was lost (ring full, overrun or framing error) */
static volatile uint8_t tx_buf[TX_RING];
static volatile uint8_t tx_head, tx_tail;

ISR(USART0_RX_vect) {
    uint8_t status = UCSR0A;
    uint8_t byte = UDR0;
    if (status & (_BV(FE0) | _BV(DOR0))) {
        rx_lost = 1;
    }
    uint8_t next = (uint8_t)((rx_head + 1) & (RX_RING - 1));
    if (next == rx_tail) {
        rx_lost = 1;
        return;
    }
    rx_buf[rx_head] = byte;
    rx_head = next;
}

ISR(USART0_UDRE_vect) {
    if (tx_head == tx_tail) {
        UCSR0B &= (uint8_t)~_BV(UDRIE0);
        return;
    }
    UDR0 = tx_buf[tx_tail];
    tx_tail = (uint8_t)((tx_tail + 1) & (TX_RING - 1));
}

static void uart_init(void) {
    UCSR0A = _BV(U2X0);
    UBRR0 = CFG_UBRR;
    UCSR0C = _BV(UCSZ01) | _BV(UCSZ00); /* 8N1 */
    UCSR0B = _BV(RXEN0) | _BV(TXEN0) | _BV(RXCIE0);
}

/* Queue bytes to send; an answer never waits for room longer than the ring takes to drain
 * (the host reads every answer before it sends the next command). */
static void uart_send(const uint8_t *p, uint8_t n) {
    for (uint8_t i = 0; i < n; i++) {
        uint8_t next = (uint8_t)((tx_head + 1) & (TX_RING - 1));
        while (next == tx_tail) {
            wdt_reset();
        }
        tx_buf[tx_head] = p[i];
        tx_head = next;
    }
    UCSR0B |= _BV(UDRIE0);
}

/* ---------------------------------------------------------------- servo outputs */

/* Channel -> compare output: timer 1 A/B/C, 3 A/B/C, 4 A/B/C, 5 A/B/C (firmware/README.md has
 * the pins). */
static volatile uint16_t *const ocr[SERVO_COUNT] = {
    &OCR1A, &OCR1B, &OCR1C, &OCR3A, &OCR3B, &OCR3C,
    &OCR4A, &OCR4B, &OCR4C, &OCR5A, &OCR5B, &OCR5C,
};
static volatile uint8_t *const tccra[4] = {&TCCR1A, &TCCR3A, &TCCR4A, &TCCR5A};
static volatile uint16_t *const tcnt[4] = {&TCNT1, &TCNT3, &TCNT4, &TCNT5};
#define COM_ALL (_BV(COM1A1) | _BV(COM1B1) | _BV(COM1C1)) /* same bits in every timer */
/* A timer's channel k (A, B, C) -> its compare-output bit. */
static const uint8_t com_bit[3] = {_BV(COM1A1), _BV(COM1B1), _BV(COM1C1)};

/* Bit k of outputs_on[t]: channel 3t + k is connected to its pin (pulsing). */
static uint8_t outputs_on[4];
/* Compare values of the last command, written to a timer in its window (below). */
static uint16_t ocr_next[SERVO_COUNT];
static uint8_t ocr_pending; /* bit t: timer t has new values */

static void servo_init(void) {
    /* Pins low while disconnected. */
    DDRB |= _BV(PB5) | _BV(PB6) | _BV(PB7);
    DDRE |= _BV(PE3) | _BV(PE4) | _BV(PE5);
    DDRH |= _BV(PH3) | _BV(PH4) | _BV(PH5);
    DDRL |= _BV(PL3) | _BV(PL4) | _BV(PL5);
    PORTB &= (uint8_t) ~(_BV(PB5) | _BV(PB6) | _BV(PB7));
    PORTE &= (uint8_t) ~(_BV(PE3) | _BV(PE4) | _BV(PE5));
    PORTH &= (uint8_t) ~(_BV(PH3) | _BV(PH4) | _BV(PH5));
    PORTL &= (uint8_t) ~(_BV(PL3) | _BV(PL4) | _BV(PL5));
    for (uint8_t c = 0; c < SERVO_COUNT; c++) {
        *ocr[c] = 2u * CFG_PULSE_MIN_US - 1u;
    }
    /* Fast PWM, TOP = ICRn (mode 14), prescaler 8: 0.5 us ticks, one period a servo refresh.
     * The four timers are started a quarter period apart, so the twelve pulses' current draws
     * are spread over the period. */
    ICR1 = ICR3 = ICR4 = ICR5 = CFG_SERVO_PERIOD_TICKS - 1u;
    TCCR1A = TCCR3A = TCCR4A = TCCR5A = _BV(WGM11);
    TCNT1 = 0;
    TCNT3 = CFG_SERVO_PERIOD_TICKS / 4u * 3u;
    TCNT4 = CFG_SERVO_PERIOD_TICKS / 4u * 2u;
    TCNT5 = CFG_SERVO_PERIOD_TICKS / 4u * 1u;
    TIMSK1 = _BV(TOIE1);
    TCCR1B = _BV(WGM13) | _BV(WGM12) | _BV(CS11);
    TCCR3B = _BV(WGM13) | _BV(WGM12) | _BV(CS11);
    TCCR4B = _BV(WGM13) | _BV(WGM12) | _BV(CS11);
    TCCR5B = _BV(WGM13) | _BV(WGM12) | _BV(CS11);
}

/* Connect or disconnect a timer's outputs, and write its compare values, only while its counter
 * is past every compare value and before its TOP: all three pins are low then, so no pulse is
 * ever cut short, stretched or started late (the chip double-buffers OCRn in this mode anyway;
 * simavr 1.6 does not, and a write while a pin is high would change that pulse). */
#define SAFE_FROM (2u * CFG_PULSE_MAX_US + 64u)
#define SAFE_TO (CFG_SERVO_PERIOD_TICKS - 256u)
static void servo_outputs(uint16_t want_mask) {
    for (uint8_t t = 0; t < 4; t++) {
        uint8_t bit = (uint8_t)(1u << t);
        uint8_t want = (uint8_t)((want_mask >> (3u * t)) & 0x07u);
        if (outputs_on[t] == want && !(ocr_pending & bit)) {
            continue;
        }
        ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
            uint16_t n = *tcnt[t];
            if (n > SAFE_FROM && n < SAFE_TO) {
                if (ocr_pending & bit) {
                    for (uint8_t c = 3 * t; c < 3 * t + 3; c++) {
                        *ocr[c] = ocr_next[c];
                    }
                    ocr_pending &= (uint8_t)~bit;
                }
                uint8_t com = 0;
                for (uint8_t k = 0; k < 3; k++) {
                    if (want & (1u << k)) com |= com_bit[k];
                }
                *tccra[t] = (uint8_t)((*tccra[t] & (uint8_t)~COM_ALL) | com);
                outputs_on[t] = want;
            }
        }
    }
}

/* ---------------------------------------------------------------- MPU6050 over TWI */

#define MPU_ADDR 0x68u
#define TW_START 0x08u
#define TW_REP_START 0x10u
#define TW_MT_SLA_ACK 0x18u
#define TW_MT_DATA_ACK 0x28u
#define TW_MR_SLA_ACK 0x40u
#define TW_MR_DATA_ACK 0x50u
#define TW_MR_DATA_NACK 0x58u

/* Register writes of the set-up: wake on the gyro's PLL, sample rate, low-pass filter, ranges,
 * data-ready flag. */
static const uint8_t mpu_setup[][2] = {
    {0x6B, 0x01},
    {0x19, CFG_MPU_SMPLRT_DIV},
    {0x1A, CFG_MPU_DLPF_CFG},
    {0x1B, (uint8_t)(CFG_MPU_GYRO_FS_SEL << 3)},
    {0x1C, (uint8_t)(CFG_MPU_ACCEL_AFS_SEL << 3)},
    {0x38, 0x01},
};
#define MPU_SETUP_N (sizeof mpu_setup / sizeof mpu_setup[0])
#define MPU_READ_FROM 0x3Au /* INT_STATUS, then ACCEL_XOUT_H .. GYRO_ZOUT_L */
#define MPU_READ_N 15u

enum twi_step {
    TWS_IDLE,
    TWS_START,
    TWS_SLA_W,
    TWS_REG,
    TWS_DATA,
    TWS_REP_START,
    TWS_SLA_R,
    TWS_READ,
    TWS_RECOVER,
};
static struct {
    uint8_t step;
    uint8_t setup_done; /* set-up writes acknowledged */
    uint8_t is_read;
    uint8_t reg, value;
    uint8_t got;
    uint8_t buf[MPU_READ_N];
    uint32_t retry_at_us;
    uint8_t recovery; /* TWS_RECOVER: edges done */
    uint32_t edge_us; /* TWS_RECOVER: the last edge */
} twi;

static int16_t accel_raw[3], gyro_raw[3];
static uint8_t imu_new;
/* The last transaction timed out or was not acknowledged; cleared by the next read that
 * completes. Sent as SENSOR_FLAG_IMU_FAULT (the IMU fields keep the last good sample). */
static uint8_t imu_fault;

static void twi_init(void) {
    TWSR = 0;                                        /* prescaler 1 */
    TWBR = (uint8_t)((F_CPU / 400000UL - 16u) / 2u); /* 400 kHz */
    PORTD |= _BV(PD0) | _BV(PD1);                    /* pull-ups (the GY-521 has its own) */
}

/* A byte and its acknowledge take 9 SCL periods (22.5 us at 400 kHz): TWINT is not looked at
 * sooner. The chip clears TWINT at once when it is written; simavr 1.6 leaves it set for a
 * while after some writes, and a stale status would be taken for the next one. */
#define TWI_BYTE_US 24u
static uint32_t twi_issued_us;

static void twi_cmd(uint8_t extra) {
    TWCR = (uint8_t)(_BV(TWINT) | _BV(TWEN) | extra);
    twi_issued_us = now_us();
}

/* After a failure the transaction starts again this much later. */
#define TWI_RETRY_US 10000u

static void twi_fail(uint32_t now) {
    twi_cmd(_BV(TWSTO));
    twi.step = TWS_IDLE;
    twi.setup_done = 0; /* a sensor that went away is set up again when it answers */
    twi.retry_at_us = now + TWI_RETRY_US;
    imu_fault = 1;
}

/* A step not done this long after it was issued (a byte takes 22.5 us, the MPU6050 does not
 * stretch the clock) is a hung bus: a slave holding SDA (or SCL) low, typically one that was
 * glitched or reset in the middle of a byte; the TWI unit would wait for it for good. */
#define TWI_TIMEOUT_US 1000u

/* Bus recovery, one edge a loop turn and at least TWI_EDGE_US apart (100 kHz at most): the TWI
 * unit off (SCL on PD0, SDA on PD1 are port pins again, released to their pull-ups), up to nine
 * clocks on SCL with SDA released until the slave lets SDA go (it finishes the byte it was
 * sending), a STOP (SDA rising while SCL is high), then the TWI unit and the MPU6050's set-up
 * from the start. The lines are driven open-drain: low, or released (input with pull-up). */
#define TWI_SCL _BV(PD0)
#define TWI_SDA _BV(PD1)
#define TWI_RECOVERY_CLOCKS 9u
#define TWI_EDGE_US 5u

static void line_low(uint8_t line) {
    PORTD &= (uint8_t)~line;
    DDRD |= line;
}

static void line_release(uint8_t line) {
    DDRD &= (uint8_t)~line;
    PORTD |= line;
}

static void twi_hung(uint32_t now) {
    TWCR = 0;
    twi.step = TWS_RECOVER;
    twi.recovery = 0;
    twi.edge_us = now;
    imu_fault = 1;
}

static void twi_recover(uint32_t now) {
    if (now - twi.edge_us < TWI_EDGE_US) {
        return;
    }
    twi.edge_us = now;
    uint8_t r = twi.recovery;
    if (r < 2u * TWI_RECOVERY_CLOCKS) {
        if (r & 1u) {
            line_release(TWI_SCL);
            twi.recovery = (uint8_t)(r + 1u);
            return;
        }
        if (!(PIND & TWI_SDA)) {
            line_low(TWI_SCL);
            twi.recovery = (uint8_t)(r + 1u);
            return;
        }
        r = 2u * TWI_RECOVERY_CLOCKS; /* SDA is free: the STOP */
    }
    switch (r - 2u * TWI_RECOVERY_CLOCKS) {
    case 0:
        line_low(TWI_SCL);
        break;
    case 1:
        line_low(TWI_SDA);
        break;
    case 2:
        line_release(TWI_SCL);
        break;
    default:
        line_release(TWI_SDA);
        twi_init();
        twi.step = TWS_IDLE;
        twi.setup_done = 0;
        twi.retry_at_us = now + TWI_RETRY_US;
        return;
    }
    twi.recovery = (uint8_t)(r + 1u);
}

/* The sensor frame's axes are the body's (x forward, y left, z up): the board is mounted with
 * its x axis forward and its z axis up (firmware/README.md). */
static void imu_take(void) {
    imu_fault = 0; /* the bus and the sensor answer */
    if (!(twi.buf[0] & 0x01)) {
        return; /* no new sample since the last read */
    }
    for (uint8_t i = 0; i < 3; i++) {
        accel_raw[i] = (int16_t)(((uint16_t)twi.buf[1 + 2 * i] << 8) | twi.buf[2 + 2 * i]);
        gyro_raw[i] = (int16_t)(((uint16_t)twi.buf[9 + 2 * i] << 8) | twi.buf[10 + 2 * i]);
    }
    imu_new = 1;
}

/* One step of the current transaction, when the TWI unit is done with the last one. */
static void twi_poll(void) {
    uint32_t now = now_us();
    if (twi.step == TWS_IDLE) {
        if ((int32_t)(now - twi.retry_at_us) < 0) {
            return;
        }
        if (twi.setup_done < MPU_SETUP_N) {
            twi.is_read = 0;
            twi.reg = mpu_setup[twi.setup_done][0];
            twi.value = mpu_setup[twi.setup_done][1];
        } else {
            twi.is_read = 1;
            twi.reg = MPU_READ_FROM;
        }
        twi.got = 0;
        twi.step = TWS_START;
        twi_cmd(_BV(TWSTA));
        return;
    }
    if (twi.step == TWS_RECOVER) {
        twi_recover(now);
        return;
    }
    uint32_t waited = now - twi_issued_us;
    if (waited < TWI_BYTE_US) {
        return;
    }
    if (!(TWCR & _BV(TWINT))) {
        if (waited > TWI_TIMEOUT_US) {
            twi_hung(now);
        }
        return;
    }
    uint8_t status = TWSR & 0xF8u;
    switch (twi.step) {
    case TWS_START:
        if (status != TW_START) break;
        TWDR = (uint8_t)(MPU_ADDR << 1);
        twi.step = TWS_SLA_W;
        twi_cmd(0);
        return;
    case TWS_SLA_W:
        /* simavr 1.6 reports an acknowledged SLA+W as 0x28 (data ACK); real TWI units never
         * do, so taking it costs nothing on the board. */
        if (status != TW_MT_SLA_ACK && status != TW_MT_DATA_ACK) break;
        TWDR = twi.reg;
        twi.step = TWS_REG;
        twi_cmd(0);
        return;
    case TWS_REG:
        if (status != TW_MT_DATA_ACK) break;
        if (twi.is_read) {
            twi.step = TWS_REP_START;
            twi_cmd(_BV(TWSTA));
        } else {
            TWDR = twi.value;
            twi.step = TWS_DATA;
            twi_cmd(0);
        }
        return;
    case TWS_DATA:
        if (status != TW_MT_DATA_ACK) break;
        twi_cmd(_BV(TWSTO));
        twi.setup_done++;
        twi.step = TWS_IDLE;
        return;
    case TWS_REP_START:
        if (status != TW_REP_START) break;
        TWDR = (uint8_t)((MPU_ADDR << 1) | 1u);
        twi.step = TWS_SLA_R;
        twi_cmd(0);
        return;
    case TWS_SLA_R:
        if (status != TW_MR_SLA_ACK) break;
        twi.step = TWS_READ;
        twi_cmd(MPU_READ_N > 1 ? _BV(TWEA) : 0);
        return;
    case TWS_READ:
        if (status != TW_MR_DATA_ACK && status != TW_MR_DATA_NACK) break;
        twi.buf[twi.got++] = TWDR;
        if (twi.got < MPU_READ_N) {
            twi_cmd(twi.got + 1u < MPU_READ_N ? _BV(TWEA) : 0);
        } else {
            twi_cmd(_BV(TWSTO));
            twi.step = TWS_IDLE;
            imu_take();
        }
        return;
    default:
        break;
    }
    twi_fail(now);
}

/* ---------------------------------------------------------------- HX711, bit-banged */

/* DOUT on PA0 (D22), PD_SCK on PA1 (D23). 24 data bits MSB first, a 25th pulse selects channel A
 * at gain 128 for the next conversion. PD_SCK high for more than 60 us powers the chip down: one
 * pulse a loop turn, interrupts only stretch it by microseconds. */
#define HX_DOUT PA0
#define HX_SCK PA1
static uint8_t hx_bit; /* pulses given in this read-out; 0 = waiting for DOUT low */
static uint32_t hx_acc;
static int32_t gauge_raw;
static uint8_t gauge_new;

static void hx711_init(void) {
    DDRA |= _BV(HX_SCK);
    DDRA &= (uint8_t)~_BV(HX_DOUT);
    PORTA &= (uint8_t)~_BV(HX_SCK);
    PORTA |= _BV(HX_DOUT); /* pull-up: a missing HX711 never looks ready */
}

static void hx711_poll(void) {
    if (hx_bit == 0 && (PINA & _BV(HX_DOUT))) {
        return; /* conversion not ready */
    }
    PORTA |= _BV(HX_SCK);
    /* DOUT is valid 0.1 us after the rising edge; PD_SCK stays high at least 0.2 us. */
    __asm__ __volatile__("nop\n\tnop\n\tnop\n\tnop\n\t");
    uint8_t bit = (PINA & _BV(HX_DOUT)) ? 1u : 0u;
    PORTA &= (uint8_t)~_BV(HX_SCK);
    if (hx_bit < 24) {
        hx_acc = (hx_acc << 1) | bit;
    }
    hx_bit++;
    if (hx_bit == 25) {
        /* Sign-extend 24 bits. */
        gauge_raw = (int32_t)(hx_acc << 8) >> 8;
        gauge_new = 1;
        hx_bit = 0;
        hx_acc = 0;
    }
}

/* ---------------------------------------------------------------- the protocol */

static struct {
    uint16_t enabled;    /* EnableServos's mask (bit i: channel i), no watchdog since */
    uint8_t have_pulses; /* a command since the last Hello */
    uint8_t limp_cmd;    /* the last command had LIMP */
    uint8_t clamped;     /* a pulse of the last command was clamped */
    uint8_t watchdog;    /* the command watchdog went off since the last Hello */
    uint8_t rx_errors;   /* bad frames since the last Hello, saturating */
    uint32_t last_command_us;
} dev;

static void count_rx_error(void) {
    if (dev.rx_errors < 0xFF) {
        dev.rx_errors++;
    }
}

static uint8_t answer_raw[MAX_RAW];

/* The robot numbers this firmware was built with, one hash a key group (config.h): the
 * controller refuses a firmware built for other numbers than its robot description's. */
static const uint16_t robot_fingerprint[CFG_FINGERPRINT_GROUPS] = CFG_FINGERPRINT;
_Static_assert(BODY_HELLO_ACK == 12u + 2u * CFG_FINGERPRINT_GROUPS,
               "the HelloAck's body holds the header's fingerprint");
static uint8_t answer_wire[MAX_WIRE];

static void answer(uint8_t len) {
    uint8_t n = frame_encode(answer_raw, len, answer_wire);
    uart_send(answer_wire, n);
}

static void go_limp(void) { dev.enabled = 0; }

static void answer_ack(uint16_t seq, uint8_t of_type, uint8_t status) {
    answer_raw[0] = FT_ACK;
    put_u16(answer_raw + 1, seq);
    answer_raw[3] = of_type;
    answer_raw[4] = status;
    answer(1 + BODY_ACK);
}

static void on_command(const uint8_t *b) {
    uint16_t seq = get_u16(b);
    dev.limp_cmd = (b[2] & COMMAND_FLAG_LIMP) ? 1 : 0;
    dev.clamped = 0;
    for (uint8_t c = 0; c < SERVO_COUNT; c++) {
        uint16_t p = get_u16(b + 3 + 2 * c);
        if (p < CFG_PULSE_MIN_US) {
            p = CFG_PULSE_MIN_US;
            dev.clamped = 1;
        } else if (p > CFG_PULSE_MAX_US) {
            p = CFG_PULSE_MAX_US;
            dev.clamped = 1;
        }
        /* High from BOTTOM through the compare match: OCR + 1 ticks; from the next period. */
        ocr_next[c] = (uint16_t)(TICKS_PER_US * p - 1u);
    }
    ocr_pending = 0x0F;
    dev.have_pulses = 1;
    dev.last_command_us = now_us();

    uint8_t flags = 0;
    if (imu_new) flags |= SENSOR_FLAG_IMU_NEW;
    if (gauge_new) flags |= SENSOR_FLAG_GAUGE_NEW;
    if (dev.enabled) flags |= SENSOR_FLAG_SERVOS_ENABLED;
    if (dev.watchdog) flags |= SENSOR_FLAG_WATCHDOG;
    if (dev.clamped) flags |= SENSOR_FLAG_PULSE_CLAMPED;
    if (imu_fault) flags |= SENSOR_FLAG_IMU_FAULT;
    imu_new = 0;
    gauge_new = 0;
    uint8_t *s = answer_raw;
    s[0] = FT_SENSOR;
    put_u16(s + 1, seq);
    put_u32(s + 3, dev.last_command_us);
    for (uint8_t i = 0; i < 3; i++) {
        put_u16(s + 7 + 2 * i, (uint16_t)accel_raw[i]);
        put_u16(s + 13 + 2 * i, (uint16_t)gyro_raw[i]);
    }
    put_u32(s + 19, (uint32_t)gauge_raw);
    s[23] = flags;
    s[24] = dev.rx_errors;
    answer(1 + BODY_SENSOR);
}

static void on_frame(const uint8_t *raw) {
    const uint8_t *b = raw + 1;
    uint16_t seq = get_u16(b);
    switch (raw[0]) {
    case FT_HELLO:
        go_limp();
        dev.have_pulses = 0;
        dev.watchdog = 0;
        dev.rx_errors = 0;
        dev.clamped = 0;
        answer_raw[0] = FT_HELLO_ACK;
        put_u16(answer_raw + 1, seq);
        put_u16(answer_raw + 3, PROTOCOL_VERSION);
        put_u16(answer_raw + 5, FIRMWARE_VERSION);
        answer_raw[7] = SERVO_COUNT;
        put_u32(answer_raw + 8, now_us());
        answer_raw[12] = reset_cause;
        for (uint8_t i = 0; i < CFG_FINGERPRINT_GROUPS; i++) {
            put_u16(answer_raw + 13 + 2 * i, robot_fingerprint[i]);
        }
        answer(1 + BODY_HELLO_ACK);
        break;
    case FT_COMMAND:
        on_command(b);
        break;
    case FT_SET_SUPPORT: {
        /* No winch on this board: the operator moves the support; the firmware only checks the
         * height is below the rig's platform. */
        uint16_t h = get_u16(b + 2);
        uint8_t ok = h == NO_SUPPORT_MM || h < CFG_PLATFORM_HEIGHT_MM;
        answer_ack(seq, FT_SET_SUPPORT, ok ? ACK_OK : ACK_REFUSED);
        break;
    }
    case FT_ENABLE_SERVOS: {
        uint16_t mask = (uint16_t)(get_u16(b + 2) & SERVO_MASK_ALL);
        if (mask) {
            dev.enabled = mask;
            dev.last_command_us = now_us();
        } else {
            go_limp();
        }
        answer_ack(seq, FT_ENABLE_SERVOS, ACK_OK);
        break;
    }
    default:
        /* A device-to-host frame: well formed, not for us; ignored (not a receive error). */
        break;
    }
}

static struct decoder decoder;
static uint8_t frame_raw[MAX_WIRE];

static void receive(void) {
    /* Everything that has arrived, at most one ring's worth a turn. */
    for (uint8_t i = 0; i < RX_RING; i++) {
        uint8_t byte;
        uint8_t lost;
        ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
            if (rx_tail == rx_head) {
                lost = 2;
                byte = 0;
            } else {
                byte = rx_buf[rx_tail];
                rx_tail = (uint8_t)((rx_tail + 1) & (RX_RING - 1));
                lost = rx_lost;
                rx_lost = 0;
            }
        }
        if (lost == 2) {
            return;
        }
        if (lost) {
            decoder_poison(&decoder);
        }
        uint8_t len;
        enum wire_error err;
        switch (decoder_push(&decoder, byte, frame_raw, &len, &err)) {
        case PUSH_FRAME:
            on_frame(frame_raw);
            break;
        case PUSH_ERROR:
            count_rx_error();
            break;
        default:
            break;
        }
    }
}

int main(void) {
    servo_init();
    uart_init();
    twi_init();
    hx711_init();
    decoder_init(&decoder);
    wdt_enable(WDTO_60MS);
    sei();
    for (;;) {
        wdt_reset();
        receive();
        if (dev.enabled && (now_us() - dev.last_command_us) > CFG_WATCHDOG_US) {
            go_limp();
            dev.watchdog = 1;
        }
        servo_outputs((dev.have_pulses && !dev.limp_cmd) ? dev.enabled : 0u);
        twi_poll();
        hx711_poll();
    }
}
