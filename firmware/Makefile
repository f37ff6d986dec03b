# Slimdog firmware for the Arduino Mega 2560. The repo's build (sim-avr/build.rs) runs this with
# BUILD=<its out dir> and CONFIG_H=<header it generated from config/slimdog.toml>; by hand:
#   cargo build -p slimdog-sim-avr     (prints the ELF's path and its flash/RAM use)
#   make -C firmware flash ELF=<that path> PORT=/dev/ttyACM0
MCU ?= atmega2560
F_CPU ?= 16000000UL
BUILD ?= build
CONFIG_H ?= $(BUILD)/config.h
ELF ?= $(BUILD)/slimdog-firmware.elf
PORT ?= /dev/ttyACM0
CC = avr-gcc
CFLAGS = -mmcu=$(MCU) -DF_CPU=$(F_CPU) -Os -std=gnu99 -Wall -Wextra -Werror \
	-ffunction-sections -fdata-sections -I$(dir $(CONFIG_H)) -Isrc
LDFLAGS = -mmcu=$(MCU) -Wl,--gc-sections

SRC = src/main.c src/wire.c

all: $(ELF) size

$(ELF): $(SRC) src/wire.h $(CONFIG_H)
	@mkdir -p $(dir $@)
	$(CC) $(CFLAGS) $(SRC) $(LDFLAGS) -o $@

size: $(ELF)
	avr-size -C --mcu=$(MCU) $(ELF)

# The Mega's bootloader (stk500v2, "wiring") at 115200 baud; -D keeps it.
flash: $(ELF)
	avrdude -p m2560 -c wiring -P $(PORT) -b 115200 -D -U flash:w:$(ELF):e

.PHONY: all size flash
