/* The C side of slimdog-sim-avr: an ATmega2560 in simavr with what Slimdog's board wires to it.
 *
 * - UART 0: bytes in through the UART's input IRQ (paced by its own XON/XOFF), bytes out from its
 *   output IRQ, each stamped with its cycle.
 * - The twelve servo pins (the compare outputs of timers 1, 3, 4, 5): every pulse's rising and
 *   falling edge cycle, from the port pins' IRQs.
 * - An MPU6050 on the TWI bus (address 0x68): a register file, a data-ready flag, samples applied
 *   only while the bus is idle (the chip's burst-read guarantee). A test can hang it: it holds
 *   SDA low and answers nothing (no TWI step of the firmware completes: TWINT never reads set),
 *   until the firmware's bus recovery has clocked SCL enough times or the test lets it go.
 * - The I2C lines as port pins (SCL PD0, SDA PD1, pulled up on the GY-521 board): the clocks
 *   and STOPs the firmware makes by hand while its TWI unit is off.
 * - A reset with given MCUSR flags (an external reset, a brown-out).
 * - An HX711 on PA0 (DOUT) / PA1 (PD_SCK): shifts a 24-bit sample out MSB first on the clock's
 *   rising edges, the 25th edge ends the read-out.
 * - The cycle at which each byte completed in the receiver (USART0 RX interrupt pending), for the
 *   answer latency.
 */
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <stdio.h>
#include <stdarg.h>

#include <simavr/sim_avr.h>
#include <simavr/sim_elf.h>
#include <simavr/sim_irq.h>
#include <simavr/sim_io.h>
#include <simavr/sim_interrupts.h>
#include <simavr/avr_uart.h>
#include <simavr/avr_twi.h>
#include <simavr/avr_ioport.h>

#define SERVOS 12
#define RING 8192u
#define USART0_RX_VECTOR 25

typedef struct {
    uint8_t byte;
    uint64_t cycle;
} sd_byte_t;

typedef struct {
    uint32_t channel;
    uint64_t rise_cycle;
    uint64_t width_cycles;
} sd_pulse_t;

struct sd_servo {
    struct sd *sd;
    uint32_t channel;
    int high;
    uint64_t rise;
};

struct sd {
    avr_t *avr;
    /* UART in */
    uint8_t in_q[RING];
    uint32_t in_head, in_tail;
    int xoff;
    avr_irq_t *uart_in;
    /* UART out */
    sd_byte_t out_q[RING];
    uint32_t out_head, out_tail;
    /* receive completions */
    uint64_t rx_cycles[RING];
    uint32_t rx_head, rx_tail;
    /* servos */
    struct sd_servo servo[SERVOS];
    sd_pulse_t pulses[RING];
    uint32_t p_head, p_tail;
    /* MPU6050 */
    avr_irq_t *twi_irq; /* our two IRQs: [0] into the AVR's TWI input, [1] from its output */
    avr_irq_t *twi_in;
    uint8_t mpu_regs[128];
    uint8_t mpu_selected;
    uint8_t mpu_index; /* bytes written since the address */
    uint8_t mpu_ptr;
    int mpu_pending;
    uint8_t mpu_pending_data[14];
    uint64_t mpu_reads;
    int mpu_hung;               /* holds SDA low, answers nothing */
    uint32_t mpu_hang_clocks;   /* SCL clocks until it lets SDA go; UINT32_MAX: until released */
    /* the I2C lines as port pins */
    avr_irq_t *scl_pin, *sda_pin;
    int scl, sda;               /* their levels */
    int own_raise;              /* the pin change is the model's own, not the firmware's */
    int sda_driven;             /* the firmware drives SDA low (DDRD bit 1) */
    uint64_t recovery_clocks;   /* SCL rising edges with SDA released while the TWI unit is off */
    uint64_t recovery_sda_pulls; /* the firmware pulled SDA low while it is off (a STOP's start) */
    uint64_t recovery_stops;    /* STOPs on the bus (SDA rising while SCL is high) while it is off */
    /* HX711 */
    avr_irq_t *hx_dout;
    int hx_sck;
    int hx_ready;
    int hx_busy;
    uint32_t hx_value;
    int hx_pending;
    uint32_t hx_pending_value;
    uint8_t hx_edges;
    uint64_t hx_reads;
    uint64_t hx_sck_rise;
    uint64_t hx_max_high_cycles;
};

typedef struct sd sd_t;

static uint32_t next(uint32_t i) { return (i + 1u) & (RING - 1u); }

/* ------------------------------------------------------------------ UART */

static void flush_in(sd_t *s) {
    while (!s->xoff && s->in_tail != s->in_head) {
        uint8_t b = s->in_q[s->in_tail];
        s->in_tail = next(s->in_tail);
        avr_raise_irq(s->uart_in, b);
    }
}

static void on_uart_out(struct avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq;
    sd_t *s = param;
    uint32_t n = next(s->out_head);
    if (n == s->out_tail) {
        return; /* the Rust side drains after every run; never full in practice */
    }
    s->out_q[s->out_head].byte = (uint8_t)value;
    s->out_q[s->out_head].cycle = s->avr->cycle;
    s->out_head = n;
}

static void on_xon(struct avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq;
    (void)value;
    sd_t *s = param;
    s->xoff = 0;
    flush_in(s);
}

static void on_xoff(struct avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq;
    (void)value;
    sd_t *s = param;
    s->xoff = 1;
}

static void on_rx_pending(struct avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq;
    sd_t *s = param;
    if (!value) {
        return;
    }
    uint32_t n = next(s->rx_head);
    if (n == s->rx_tail) {
        s->rx_tail = next(s->rx_tail);
    }
    s->rx_cycles[s->rx_head] = s->avr->cycle;
    s->rx_head = n;
}

/* ------------------------------------------------------------------ servo pins */

static void on_servo_pin(struct avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq;
    struct sd_servo *p = param;
    sd_t *s = p->sd;
    int v = value ? 1 : 0;
    if (v == p->high) {
        return;
    }
    p->high = v;
    if (v) {
        p->rise = s->avr->cycle;
        return;
    }
    uint32_t n = next(s->p_head);
    if (n == s->p_tail) {
        s->p_tail = next(s->p_tail);
    }
    s->pulses[s->p_head].channel = p->channel;
    s->pulses[s->p_head].rise_cycle = p->rise;
    s->pulses[s->p_head].width_cycles = s->avr->cycle - p->rise;
    s->p_head = n;
}

/* ------------------------------------------------------------------ MPU6050 */

#define MPU_ADDR 0x68u

static void mpu_apply_pending(sd_t *s) {
    if (!s->mpu_pending) {
        return;
    }
    /* 0x3B..0x40 accel, 0x41..0x42 temperature, 0x43..0x48 gyro */
    memcpy(&s->mpu_regs[0x3B], s->mpu_pending_data, 6);
    memcpy(&s->mpu_regs[0x43], s->mpu_pending_data + 8, 6);
    s->mpu_regs[0x3A] |= 0x01; /* DATA_RDY_INT */
    s->mpu_pending = 0;
}

static void on_twi(struct avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq;
    sd_t *s = param;
    if (s->mpu_hung) {
        return; /* it answers nothing */
    }
    avr_twi_msg_irq_t v;
    v.u.v = value;
    if (v.u.twi.msg & TWI_COND_STOP) {
        s->mpu_selected = 0;
        mpu_apply_pending(s);
    }
    if (v.u.twi.msg & TWI_COND_START) {
        s->mpu_selected = 0;
        s->mpu_index = 0;
        if ((v.u.twi.addr >> 1) == MPU_ADDR) {
            s->mpu_selected = v.u.twi.addr;
            avr_raise_irq(s->twi_in, avr_twi_irq_msg(TWI_COND_ACK, s->mpu_selected, 1));
        } else {
            mpu_apply_pending(s);
        }
    }
    if (!s->mpu_selected) {
        return;
    }
    if (v.u.twi.msg & TWI_COND_WRITE) {
        avr_raise_irq(s->twi_in, avr_twi_irq_msg(TWI_COND_ACK, s->mpu_selected, 1));
        if (s->mpu_index == 0) {
            s->mpu_ptr = v.u.twi.data & 0x7F;
        } else {
            s->mpu_regs[s->mpu_ptr & 0x7F] = v.u.twi.data;
            s->mpu_ptr++;
        }
        s->mpu_index++;
    }
    if (v.u.twi.msg & TWI_COND_READ) {
        uint8_t reg = s->mpu_ptr & 0x7F;
        uint8_t data = s->mpu_regs[reg];
        if (reg == 0x3A) {
            s->mpu_regs[0x3A] &= (uint8_t)~0x01u; /* INT_STATUS clears on read */
            s->mpu_reads++;
        }
        avr_raise_irq(s->twi_in, avr_twi_irq_msg(TWI_COND_READ, s->mpu_selected, data));
        s->mpu_ptr++;
    }
}

/* TWCR (data address 0xBC on the ATmega2560) and its TWINT and TWEN bits. */
#define TWCR_ADDR 0xBCu
#define TWCR_TWINT 0x80u
#define TWCR_TWEN 0x04u

/* While the sensor is hung no TWI step ends: TWINT never reads set. */
static uint8_t on_twcr_read(struct avr_t *avr, avr_io_addr_t addr, void *param) {
    sd_t *s = param;
    uint8_t v = avr->data[addr];
    if (s->mpu_hung) {
        v &= (uint8_t)~TWCR_TWINT;
    }
    return v;
}

static int twi_enabled(const sd_t *s) { return (s->avr->data[TWCR_ADDR] & TWCR_TWEN) != 0; }

/* The level the bus gives a released line: the board's pull-ups, SDA low while the sensor holds
 * it. Applied to the pin now if the firmware is not driving it. */
static void i2c_set_external(sd_t *s) {
    uint8_t sda = s->mpu_hung ? 0u : 1u;
    avr_ioport_external_t ext = {.name = 'D', .mask = 0x03, .value = (uint8_t)(0x01u | (sda << 1))};
    avr_ioctl(s->avr, AVR_IOCTL_IOPORT_SET_EXTERNAL('D'), &ext);
    avr_ioport_state_t st;
    if (avr_ioctl(s->avr, AVR_IOCTL_IOPORT_GETSTATE('D'), &st) == 0 && !(st.ddr & 0x02u)) {
        s->own_raise = 1;
        avr_raise_irq(s->sda_pin, sda);
        s->own_raise = 0;
    }
}

static void on_scl_pin(struct avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq;
    sd_t *s = param;
    int v = value ? 1 : 0;
    if (v == s->scl) {
        return;
    }
    s->scl = v;
    if (!v || twi_enabled(s)) {
        return;
    }
    if (s->sda_driven) {
        return; /* the rise of a STOP the firmware makes, not a clock */
    }
    s->recovery_clocks++;
    /* A sensor stuck in a byte shifts a bit out on each clock and lets SDA go at its end. */
    if (s->mpu_hung && s->mpu_hang_clocks != UINT32_MAX && --s->mpu_hang_clocks == 0) {
        s->mpu_hung = 0;
        i2c_set_external(s);
    }
}

static void on_port_d_direction(struct avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq;
    sd_t *s = param;
    int driven = (value & 0x02u) != 0;
    if (driven && !s->sda_driven && !twi_enabled(s)) {
        s->recovery_sda_pulls++;
    }
    s->sda_driven = driven;
}

static void on_sda_pin(struct avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq;
    sd_t *s = param;
    int v = value ? 1 : 0;
    if (v == s->sda) {
        return;
    }
    s->sda = v;
    if (v && s->scl && !s->own_raise && !twi_enabled(s)) {
        s->recovery_stops++;
    }
}

/* ------------------------------------------------------------------ HX711 */

static void hx_set_dout(sd_t *s, int v) { avr_raise_irq(s->hx_dout, v ? 1 : 0); }

static void hx_new_sample(sd_t *s, uint32_t value) {
    s->hx_value = value & 0xFFFFFFu;
    s->hx_ready = 1;
    hx_set_dout(s, 0);
}

static void on_hx_sck(struct avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq;
    sd_t *s = param;
    int v = value ? 1 : 0;
    if (v == s->hx_sck) {
        return;
    }
    s->hx_sck = v;
    if (!v) {
        uint64_t high = s->avr->cycle - s->hx_sck_rise;
        if (high > s->hx_max_high_cycles) {
            s->hx_max_high_cycles = high;
        }
        return;
    }
    s->hx_sck_rise = s->avr->cycle;
    if (!s->hx_ready && !s->hx_busy) {
        return; /* a clock while not ready: ignored */
    }
    s->hx_busy = 1;
    s->hx_ready = 0;
    if (s->hx_edges < 24) {
        hx_set_dout(s, (s->hx_value >> (23 - s->hx_edges)) & 1u);
        s->hx_edges++;
        return;
    }
    /* The 25th edge: gain 128 on channel A, DOUT back high until the next conversion. */
    s->hx_edges = 0;
    s->hx_busy = 0;
    s->hx_reads++;
    hx_set_dout(s, 1);
    if (s->hx_pending) {
        s->hx_pending = 0;
        hx_new_sample(s, s->hx_pending_value);
    }
}

/* ------------------------------------------------------------------ the API */

static const char *servo_ports = "BBBEEEHHHLLL";
static const uint8_t servo_bits[SERVOS] = {5, 6, 7, 3, 4, 5, 3, 4, 5, 3, 4, 5};

/* simavr's messages (the ELF loader's "Loaded ... .text") would go to the simulator's stdout,
 * which carries the serial link's path: errors only, to stderr. */
static void quiet_logger(struct avr_t *avr, const int level, const char *format, va_list ap) {
    (void)avr;
    if (level <= LOG_ERROR) {
        vfprintf(stderr, format, ap);
    }
}

sd_t *sd_new(const char *elf_path, uint32_t frequency, char *err, size_t err_len) {
    avr_global_logger_set(quiet_logger);
    elf_firmware_t fw;
    memset(&fw, 0, sizeof fw);
    if (elf_read_firmware(elf_path, &fw) != 0) {
        snprintf(err, err_len, "simavr could not read the firmware ELF %s", elf_path);
        return NULL;
    }
    avr_t *avr = avr_make_mcu_by_name("atmega2560");
    if (!avr) {
        snprintf(err, err_len, "simavr has no atmega2560 core");
        return NULL;
    }
    if (avr_init(avr) != 0) {
        snprintf(err, err_len, "simavr could not initialise the atmega2560");
        return NULL;
    }
    avr->log = 0;
    avr_load_firmware(avr, &fw);
    avr->frequency = frequency;

    sd_t *s = calloc(1, sizeof *s);
    if (!s) {
        snprintf(err, err_len, "out of memory");
        return NULL;
    }
    s->avr = avr;

    /* UART 0 */
    uint32_t flags = 0;
    avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
    flags &= ~(uint32_t)AVR_UART_FLAG_STDIO;
    avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
    s->uart_in = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT),
                            on_uart_out, s);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON),
                            on_xon, s);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF),
                            on_xoff, s);
    avr_irq_t *rx = avr_get_interrupt_irq(avr, USART0_RX_VECTOR);
    if (rx) {
        avr_irq_register_notify(rx + AVR_INT_IRQ_PENDING, on_rx_pending, s);
    }

    /* servos */
    for (uint32_t c = 0; c < SERVOS; c++) {
        s->servo[c].sd = s;
        s->servo[c].channel = c;
        avr_irq_t *pin =
            avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ(servo_ports[c]), servo_bits[c]);
        avr_irq_register_notify(pin, on_servo_pin, &s->servo[c]);
    }

    /* MPU6050 */
    static const char *twi_names[2] = {"8<mpu6050.in", "32>mpu6050.out"};
    s->twi_irq = avr_alloc_irq(&avr->irq_pool, 0, 2, twi_names);
    s->twi_in = s->twi_irq + 0;
    avr_connect_irq(s->twi_irq + 0, avr_io_getirq(avr, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_INPUT));
    avr_connect_irq(avr_io_getirq(avr, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_OUTPUT), s->twi_irq + 1);
    avr_irq_register_notify(s->twi_irq + 1, on_twi, s);
    s->mpu_regs[0x75] = 0x68; /* WHO_AM_I */
    s->mpu_regs[0x6B] = 0x40; /* sleeping after power-up */
    avr_register_io_read(avr, TWCR_ADDR, on_twcr_read, s);

    /* the I2C lines */
    s->scl_pin = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('D'), 0);
    s->sda_pin = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('D'), 1);
    s->scl = s->sda = 1;
    avr_irq_register_notify(s->scl_pin, on_scl_pin, s);
    avr_irq_register_notify(s->sda_pin, on_sda_pin, s);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('D'), IOPORT_IRQ_DIRECTION_ALL),
                            on_port_d_direction, s);
    i2c_set_external(s);

    /* HX711 */
    s->hx_dout = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('A'), 0);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('A'), 1), on_hx_sck, s);
    hx_set_dout(s, 1);
    return s;
}

void sd_free(sd_t *s) {
    if (!s) {
        return;
    }
    avr_terminate(s->avr);
    free(s->avr);
    free(s);
}

uint64_t sd_cycle(const sd_t *s) { return s->avr->cycle; }

/* Run until the cycle counter reaches `until`. Returns 0, or the simavr state when the core
 * stopped (crashed or done). */
int sd_run_until(sd_t *s, uint64_t until) {
    while (s->avr->cycle < until) {
        flush_in(s);
        int state = avr_run(s->avr);
        if (state == cpu_Done || state == cpu_Crashed) {
            return state;
        }
    }
    return 0;
}

/* Queue bytes for the UART's receiver; returns how many fit. */
size_t sd_uart_push(sd_t *s, const uint8_t *bytes, size_t n) {
    size_t i = 0;
    for (; i < n; i++) {
        uint32_t nx = next(s->in_head);
        if (nx == s->in_tail) {
            break;
        }
        s->in_q[s->in_head] = bytes[i];
        s->in_head = nx;
    }
    flush_in(s);
    return i;
}

/* Bytes queued for the receiver and not yet handed to the UART. */
size_t sd_uart_queued(const sd_t *s) { return (s->in_head - s->in_tail) & (RING - 1u); }

size_t sd_uart_take(sd_t *s, sd_byte_t *out, size_t cap) {
    size_t n = 0;
    while (n < cap && s->out_tail != s->out_head) {
        out[n++] = s->out_q[s->out_tail];
        s->out_tail = next(s->out_tail);
    }
    return n;
}

size_t sd_rx_take(sd_t *s, uint64_t *out, size_t cap) {
    size_t n = 0;
    while (n < cap && s->rx_tail != s->rx_head) {
        out[n++] = s->rx_cycles[s->rx_tail];
        s->rx_tail = next(s->rx_tail);
    }
    return n;
}

size_t sd_pulses_take(sd_t *s, sd_pulse_t *out, size_t cap) {
    size_t n = 0;
    while (n < cap && s->p_tail != s->p_head) {
        out[n++] = s->pulses[s->p_tail];
        s->p_tail = next(s->p_tail);
    }
    return n;
}

/* Whether each servo pin is high now (bit c for channel c). */
uint32_t sd_servo_levels(const sd_t *s) {
    uint32_t m = 0;
    for (uint32_t c = 0; c < SERVOS; c++) {
        if (s->servo[c].high) {
            m |= 1u << c;
        }
    }
    return m;
}

/* A new IMU sample (raw counts, big-endian in the registers as on the chip). */
void sd_imu_sample(sd_t *s, const int16_t accel[3], const int16_t gyro[3]) {
    for (int i = 0; i < 3; i++) {
        s->mpu_pending_data[2 * i] = (uint8_t)((uint16_t)accel[i] >> 8);
        s->mpu_pending_data[2 * i + 1] = (uint8_t)accel[i];
        s->mpu_pending_data[8 + 2 * i] = (uint8_t)((uint16_t)gyro[i] >> 8);
        s->mpu_pending_data[8 + 2 * i + 1] = (uint8_t)gyro[i];
    }
    s->mpu_pending = 1;
    if (!s->mpu_selected) {
        mpu_apply_pending(s);
    }
}

void sd_mpu_registers(const sd_t *s, uint8_t out[128]) { memcpy(out, s->mpu_regs, 128); }

uint64_t sd_mpu_reads(const sd_t *s) { return s->mpu_reads; }

/* A finished HX711 conversion (24-bit two's complement in the low bits). */
void sd_gauge_sample(sd_t *s, int32_t counts) {
    uint32_t v = (uint32_t)counts & 0xFFFFFFu;
    if (s->hx_busy) {
        s->hx_pending = 1;
        s->hx_pending_value = v;
        return;
    }
    hx_new_sample(s, v);
}

uint64_t sd_gauge_reads(const sd_t *s) { return s->hx_reads; }

uint64_t sd_gauge_max_sck_high_cycles(const sd_t *s) { return s->hx_max_high_cycles; }

/* Hang the MPU6050 (clocks > 0): it holds SDA low and answers nothing, as a chip glitched in the
 * middle of a byte; its registers are back at their power-up values (it must be set up again).
 * It lets go after `clocks` SCL clocks of the firmware's recovery (UINT32_MAX: only when
 * released); clocks = 0 releases it now. */
void sd_mpu_hang(sd_t *s, uint32_t clocks) {
    if (clocks == 0) {
        s->mpu_hung = 0;
    } else {
        s->mpu_hung = 1;
        s->mpu_hang_clocks = clocks;
        s->mpu_selected = 0;
        memset(s->mpu_regs, 0, sizeof s->mpu_regs);
        s->mpu_regs[0x75] = 0x68;
        s->mpu_regs[0x6B] = 0x40;
    }
    i2c_set_external(s);
}

int sd_mpu_hung(const sd_t *s) { return s->mpu_hung; }

/* What the firmware did by hand on the I2C lines while its TWI unit was off: clocks on SCL with
 * SDA released, the times it pulled SDA low (to make a STOP), and the STOPs the bus showed (none
 * while the sensor holds SDA low). */
void sd_i2c_recovery(const sd_t *s, uint64_t *clocks, uint64_t *sda_pulls, uint64_t *stops) {
    *clocks = s->recovery_clocks;
    *sda_pulls = s->recovery_sda_pulls;
    *stops = s->recovery_stops;
}

/* Reset the chip (registers, I/O, the program counter; SRAM is kept, as on the chip) with the
 * MCUSR flags `mcusr` (bit 0 power-on, 1 external, 2 brown-out, 3 watchdog). */
void sd_reset(sd_t *s, uint8_t mcusr) {
    avr_reset(s->avr);
    s->avr->data[s->avr->reset_flags.porf.reg] = mcusr;
    s->scl = s->sda = 1;
    s->sda_driven = 0;
    i2c_set_external(s);
}
