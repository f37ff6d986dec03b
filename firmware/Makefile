# Slimdog firmware for the Arduino Mega 2560. By hand, from a clean tree:
#   make -C firmware flash PORT=/dev/ttyACM0     (builds build/config.h, the ELF and the HEX)
#   make -C firmware hex ROBOT=/path/to/my-slimdog.toml
# Without CONFIG_H on the command line the header is generated here from ROBOT (a path from
# firmware/) by `slimdog firmware header`, which cargo builds and runs from this checkout (or
# SLIMDOG=<a slimdog binary> firmware header). `slimdog firmware build` and sim-avr/build.rs
# write the header themselves and run this with BUILD, CONFIG_H, ELF and HEX.
MCU ?= atmega2560
F_CPU ?= 16000000UL
BUILD ?= build
ROBOT ?= ../config/slimdog.toml
CONFIG_H ?= $(BUILD)/config.h
ELF ?= $(BUILD)/slimdog-firmware.elf
HEX ?= $(BUILD)/slimdog-firmware.hex
PORT ?= /dev/ttyACM0
PROGRAMMER ?= wiring
SLIMDOG ?= cargo run --quiet --manifest-path $(CURDIR)/../Cargo.toml -p slimdog --
CC = avr-gcc
CFLAGS = -mmcu=$(MCU) -DF_CPU=$(F_CPU) -Os -std=gnu99 -Wall -Wextra -Werror \
	-ffunction-sections -fdata-sections -I$(dir $(CONFIG_H)) -Isrc
LDFLAGS = -mmcu=$(MCU) -Wl,--gc-sections

SRC = src/main.c src/wire.c

all: $(ELF) size

hex: $(HEX)

# The robot numbers the firmware bakes in; a description it cannot carry out is refused with the
# file, key, value and rule.
ifneq ($(origin CONFIG_H),command line)
$(CONFIG_H): $(ROBOT)
	@mkdir -p $(dir $@)
	$(SLIMDOG) firmware header --robot $(ROBOT) --out $@
endif

$(ELF): $(SRC) src/wire.h $(CONFIG_H)
	@mkdir -p $(dir $@)
	$(CC) $(CFLAGS) $(SRC) $(LDFLAGS) -o $@

# The flash image: .text and .data's initial values (at their load addresses), Intel HEX.
$(HEX): $(ELF)
	avr-objcopy -O ihex -j .text -j .data $< $@

size: $(ELF)
	avr-size -C --mcu=$(MCU) $(ELF)

# The Mega's bootloader (stk500v2, "wiring") at 115200 baud; -D keeps it (no chip erase).
# A port path that does not exist is refused first: avrdude 7.1 does not stop on one.
flash: $(HEX)
	@case "$(PORT)" in /*) test -e "$(PORT)" || { echo "flash: PORT=$(PORT) does not exist (is the Mega plugged in? ls /dev/ttyACM* /dev/ttyUSB*)" >&2; exit 1; };; esac
	avrdude -p m2560 -c $(PROGRAMMER) -P $(PORT) -b 115200 -D -U flash:w:$(HEX):i

clean:
	rm -f $(CONFIG_H) $(ELF) $(HEX)

.DELETE_ON_ERROR:
.PHONY: all hex size flash clean
