# Build the catapult profile player for an Arduino Uno with avr-gcc and the Debian Arduino core
# (no IDE). See README.md.
#
#   make -C firmware [PROFILES=path/to/profiles.h] [BUILD=dir] [CORE_BUILD=dir]
#   make -C firmware hex        # $(BUILD)/catapult_player.hex for avrdude
#   make -C firmware sim        # $(BUILD)/harness, the libsimavr test harness
#   make -C firmware pty        # $(BUILD)/uart_pty, the firmware in libsimavr with UART0 on a pseudo-terminal
#   make -C firmware size       # flash/RAM use of the built ELF, fails above the limits
#
# PROFILES is taken relative to firmware/ (make -C changes directory) or, failing that, to the
# directory make was started from; an absolute path always works.
# Packages: gcc-avr avr-libc binutils-avr simavr libsimavr-dev arduino-core-avr

PROFILES   ?= profiles_default.h
BUILD      ?= build
CORE_BUILD ?= $(BUILD)/core
# bytes of flash left by the Uno's bootloader
FLASH_MAX  ?= 32256
# bytes of static RAM (.data + .bss + .noinit); the rest of the 2048 B is the stack reserve
RAM_MAX    ?= 1536
MCU        := atmega328p
F_CPU      := 16000000L
SKETCH     := catapult_player
PORT       ?= /dev/ttyACM0

ARDUINO_AVR ?= $(patsubst %/boards.txt,%,$(firstword $(shell dpkg -L arduino-core-avr 2>/dev/null | grep '/avr/boards.txt$$')))
ifeq ($(ARDUINO_AVR),)
ARDUINO_AVR := /usr/share/arduino/hardware/arduino/avr
endif
CORE_DIR    := $(ARDUINO_AVR)/cores/arduino
VARIANT_DIR := $(ARDUINO_AVR)/variants/standard

PROFILES_PATH := $(firstword $(wildcard $(PROFILES)) $(wildcard $(PWD)/$(PROFILES)))

CC  := avr-gcc
CXX := avr-g++
AR  := avr-gcc-ar
OBJCOPY := avr-objcopy
SIZE := avr-size

DEFS   := -mmcu=$(MCU) -DF_CPU=$(F_CPU) -DARDUINO=10819 -DARDUINO_AVR_UNO -DARDUINO_ARCH_AVR -DDECIMAL_DIG=__DECIMAL_DIG__
INCS   := -I$(CORE_DIR) -I$(VARIANT_DIR)
CFLAGS_CORE   := -c -g -Os -w -std=gnu11 -ffunction-sections -fdata-sections -flto -fno-fat-lto-objects $(DEFS) $(INCS)
CXXFLAGS_CORE := -c -g -Os -w -std=gnu++11 -fpermissive -fno-exceptions -ffunction-sections -fdata-sections \
                 -fno-threadsafe-statics -Wno-error=narrowing -flto $(DEFS) $(INCS)
ASFLAGS_CORE  := -c -g -x assembler-with-cpp -flto $(DEFS) $(INCS)
CXXFLAGS_SKETCH := -c -g -Os -Wall -Wextra -std=gnu++11 -fno-exceptions -ffunction-sections -fdata-sections \
                   -fno-threadsafe-statics -flto $(DEFS) $(INCS) -I$(BUILD)/include
LDFLAGS := -w -Os -g -flto -fuse-linker-plugin -Wl,--gc-sections -mmcu=$(MCU)

CORE_C   := $(wildcard $(CORE_DIR)/*.c)
CORE_CPP := $(wildcard $(CORE_DIR)/*.cpp)
CORE_S   := $(wildcard $(CORE_DIR)/*.S)
CORE_OBJ := $(patsubst $(CORE_DIR)/%,$(CORE_BUILD)/%.o,$(CORE_C) $(CORE_CPP) $(CORE_S))
CORE_A   := $(CORE_BUILD)/core.a

ELF := $(BUILD)/$(SKETCH).elf
HEX := $(BUILD)/$(SKETCH).hex
HARNESS := $(BUILD)/harness
PTY     := $(BUILD)/uart_pty

.PHONY: all hex sim pty size core flash clean FORCE

all: $(ELF) size

hex: $(HEX)

core: $(CORE_A)

sim: $(HARNESS)

pty: $(PTY)

$(CORE_BUILD)/%.c.o: $(CORE_DIR)/%.c
	@mkdir -p $(@D)
	$(CC) $(CFLAGS_CORE) $< -o $@

$(CORE_BUILD)/%.cpp.o: $(CORE_DIR)/%.cpp
	@mkdir -p $(@D)
	$(CXX) $(CXXFLAGS_CORE) $< -o $@

$(CORE_BUILD)/%.S.o: $(CORE_DIR)/%.S
	@mkdir -p $(@D)
	$(CC) $(ASFLAGS_CORE) $< -o $@

$(CORE_A): $(CORE_OBJ)
	rm -f $@
	$(AR) rcs $@ $^

# The header is copied (only when its content changed) so that the build records what it used.
$(BUILD)/include/profiles.h: FORCE
	@test -n "$(PROFILES_PATH)" || { echo "error: PROFILES=$(PROFILES): no such file (relative to firmware/ or $(PWD))" >&2; exit 2; }
	@mkdir -p $(@D)
	@cmp -s "$(PROFILES_PATH)" $@ || cp "$(PROFILES_PATH)" $@

$(BUILD)/$(SKETCH).cpp: $(SKETCH)/$(SKETCH).ino
	@mkdir -p $(@D)
	{ echo '#include <Arduino.h>'; echo '#line 1 "$(CURDIR)/$<"'; cat $<; } > $@

$(BUILD)/$(SKETCH).o: $(BUILD)/$(SKETCH).cpp $(BUILD)/include/profiles.h
	$(CXX) $(CXXFLAGS_SKETCH) $< -o $@

$(ELF): $(BUILD)/$(SKETCH).o $(CORE_A)
	$(CC) $(LDFLAGS) -o $@ $(BUILD)/$(SKETCH).o $(CORE_A) -lm

$(HEX): $(ELF)
	$(OBJCOPY) -O ihex -R .eeprom $< $@

# flash = .text + .data, static RAM = .data + .bss + .noinit (avr-size -A)
size: $(ELF)
	@$(SIZE) -A $(ELF) | awk -v fmax=$(FLASH_MAX) -v rmax=$(RAM_MAX) -v elf=$(ELF) ' \
	  $$1 == ".text" { t = $$2 } $$1 == ".data" { d = $$2 } $$1 == ".bss" { b = $$2 } $$1 == ".noinit" { n = $$2 } \
	  END { flash = t + d; ram = d + b + n; \
	        printf "%s: flash %d / %d B (%.1f %%), static RAM %d / %d B\n", elf, flash, fmax, 100 * flash / fmax, ram, rmax; \
	        if (flash > fmax) { print "error: flash use " flash " B exceeds " fmax " B" > "/dev/stderr"; exit 1 } \
	        if (ram > rmax) { print "error: static RAM use " ram " B exceeds " rmax " B" > "/dev/stderr"; exit 1 } }'

# Not run by any test: flashes the Uno through its bootloader (Debian package avrdude).
flash: $(HEX)
	avrdude -p atmega328p -c arduino -P $(PORT) -b 115200 -U flash:w:$(HEX):i

$(HARNESS): sim/harness.c
	@mkdir -p $(@D)
	cc -O2 -Wall -Wextra -I/usr/include/simavr -o $@ $< -lsimavr

$(PTY): sim/uart_pty.c
	@mkdir -p $(@D)
	cc -O2 -Wall -Wextra -I/usr/include/simavr -o $@ $< -lsimavr

clean:
	rm -rf $(BUILD)

FORCE:
