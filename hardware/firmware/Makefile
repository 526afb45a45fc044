# PCFLU acquisition firmware (ATmega328P, 16 MHz) and the host build of its portable core.
#   make            -> build/pcflu.elf (AVR; load the ELF, not a hex file, to keep .mmcu)
#   make host       -> build/libpcflu_core.so (host gcc, for ctypes) and build/test_core (C unit tests)
#   make test       -> run the C unit tests of the portable core (host, with sanitizers)
BUILD ?= build
MCU = atmega328p
F_CPU = 16000000UL
AVR_CC = avr-gcc
# simavr's avr_mcu_section.h; never -I/usr/include with avr-gcc
AVR_CFLAGS = -mmcu=$(MCU) -DF_CPU=$(F_CPU) -Os -std=gnu99 -Wall -Wextra -I/usr/include/simavr/avr
# keep simavr's .mmcu section out of flash: placed between .text and .data it shifts the .data
# load address and the start-up code copies garbage into the initialised data
AVR_LDFLAGS = -Wl,--undefined=_mmcu,--section-start=.mmcu=0x910000
HOST_CC ?= gcc
HOST_CFLAGS = -std=c99 -O1 -g -Wall -Wextra -pedantic
SANITIZE = -fsanitize=address,undefined -fno-omit-frame-pointer

all: $(BUILD)/pcflu.elf

$(BUILD):
	mkdir -p $(BUILD)

$(BUILD)/pcflu.elf: main.c pcflu_core.c pcflu_core.h Makefile | $(BUILD)
	$(AVR_CC) $(AVR_CFLAGS) $(AVR_LDFLAGS) -o $@ main.c pcflu_core.c
	avr-size $@

host: $(BUILD)/libpcflu_core.so $(BUILD)/test_core

$(BUILD)/libpcflu_core.so: pcflu_core.c pcflu_core.h | $(BUILD)
	$(HOST_CC) $(HOST_CFLAGS) -shared -fPIC -o $@ pcflu_core.c

$(BUILD)/test_core: test_core.c pcflu_core.c pcflu_core.h | $(BUILD)
	$(HOST_CC) $(HOST_CFLAGS) $(SANITIZE) -o $@ test_core.c pcflu_core.c

test: $(BUILD)/test_core
	./$(BUILD)/test_core

clean:
	rm -rf $(BUILD)

.PHONY: all host test clean
