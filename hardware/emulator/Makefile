# Emulated PCFLU board: the firmware ELF on libsimavr (see pcflu_emu.c).
#   make   -> build/pcflu_emu  (and the firmware, hardware/firmware/build/pcflu.elf)
BUILD ?= build
CC ?= gcc
CFLAGS = -std=c99 -O2 -Wall -Wextra
# pkg-config simavr fails on Debian: spell the libraries out
LDLIBS = -lsimavrparts -lsimavr -lpthread -lutil -lm

all: $(BUILD)/pcflu_emu firmware

firmware:
	$(MAKE) -C ../firmware

$(BUILD):
	mkdir -p $(BUILD)

$(BUILD)/pcflu_emu: pcflu_emu.c | $(BUILD)
	$(CC) $(CFLAGS) -o $@ pcflu_emu.c $(LDLIBS)

clean:
	rm -rf $(BUILD)

.PHONY: all firmware clean
