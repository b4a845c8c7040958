# Firmware for the Arduino MEGA 2560 (ATmega2560, 16 MHz), built with Debian's gcc-avr,
# avr-libc and arduino-core-avr (no Arduino IDE needed; the sketch stays IDE-compatible).
#
#   make            build/pfpa_rig.elf and .hex, print flash/RAM use (avr-size)
#   make host       build/host/libpfpa_fw.so: control + protocol sources for the host tests
#   make sim        build/pfpa_sim: the simavr harness (C, libsimavr)
#   make check      all of the above, run the harness, write build/report.json
#   make link-check the link under overload in simavr, write build/link_report.json
#   make header     regenerate pfpa_rig/protocol_gen.h from pfpa_blocks/rig/protocol/
#   make profile    where the PIDSMC tick's cycles go, per function (tools/profile_tick.py)
#   make upload     flash build/pfpa_rig.hex to a MEGA 2560 on PORT (default /dev/ttyACM0;
#                   needs avrdude: apt-get install avrdude, or upload from the Arduino IDE)
#   make clean
#
# Keep parallel builds at -j2 or less on shared machines.

SKETCH   := pfpa_rig
SRC_DIR  := $(SKETCH)
BUILD    := build
CORE_DIR ?= /usr/share/arduino/hardware/arduino/avr/cores/arduino
VARIANT  ?= /usr/share/arduino/hardware/arduino/avr/variants/mega
PYTHON   ?= python3
SIM_SECONDS ?= 12

AVR_CC   := avr-gcc
AVR_CXX  := avr-g++
AVR_OBJCOPY := avr-objcopy
AVR_SIZE := avr-size
AVR_AR   := avr-gcc-ar

MCU_FLAGS := -mmcu=atmega2560 -DF_CPU=16000000L -DARDUINO=10807 -DARDUINO_AVR_MEGA2560 \
             -DARDUINO_ARCH_AVR -DDECIMAL_DIG=9
# -Os as the Arduino IDE uses; the tick's float code is in avr-libc's assembler routines.
OPT       := -Os -mstrict-X
COMMON    := $(MCU_FLAGS) $(OPT) -g -ffunction-sections -fdata-sections -Wall \
             -I$(CORE_DIR) -I$(VARIANT)
AVR_CFLAGS   := $(COMMON) -std=gnu11
AVR_CXXFLAGS := $(COMMON) -std=gnu++11 -fno-exceptions -fno-threadsafe-statics -fpermissive
AVR_LDFLAGS  := -mmcu=atmega2560 -Os -Wl,--gc-sections

SKETCH_SRCS := $(wildcard $(SRC_DIR)/*.cpp)
SKETCH_HDRS := $(wildcard $(SRC_DIR)/*.h)
CORE_C   := $(wildcard $(CORE_DIR)/*.c)
CORE_CPP := $(wildcard $(CORE_DIR)/*.cpp)
CORE_S   := $(wildcard $(CORE_DIR)/*.S)
CORE_OBJS := $(patsubst $(CORE_DIR)/%,$(BUILD)/core/%.o,$(CORE_C) $(CORE_CPP) $(CORE_S))
SKETCH_OBJS := $(patsubst $(SRC_DIR)/%.cpp,$(BUILD)/sketch/%.o,$(SKETCH_SRCS)) \
               $(BUILD)/sketch/$(SKETCH).ino.o

HOST_SRCS := $(SRC_DIR)/pfpa_control.cpp $(SRC_DIR)/pfpa_protocol.cpp $(SRC_DIR)/pfpa_excitation.cpp
HOST_LIB  := $(BUILD)/host/libpfpa_fw.so
SIM_BIN   := $(BUILD)/pfpa_sim

.PHONY: all host sim check link-check header size profile upload clean

all: $(BUILD)/$(SKETCH).hex size

$(BUILD)/core/%.c.o: $(CORE_DIR)/%.c
	@mkdir -p $(dir $@)
	$(AVR_CC) $(AVR_CFLAGS) -c $< -o $@
$(BUILD)/core/%.cpp.o: $(CORE_DIR)/%.cpp
	@mkdir -p $(dir $@)
	$(AVR_CXX) $(AVR_CXXFLAGS) -c $< -o $@
$(BUILD)/core/%.S.o: $(CORE_DIR)/%.S
	@mkdir -p $(dir $@)
	$(AVR_CC) $(MCU_FLAGS) -x assembler-with-cpp -I$(CORE_DIR) -I$(VARIANT) -c $< -o $@

$(BUILD)/core.a: $(CORE_OBJS)
	rm -f $@
	$(AVR_AR) rcs $@ $^

$(BUILD)/sketch/%.o: $(SRC_DIR)/%.cpp $(SKETCH_HDRS)
	@mkdir -p $(dir $@)
	$(AVR_CXX) $(AVR_CXXFLAGS) -c $< -o $@

# The IDE compiles the .ino as C++ with Arduino.h included first; so do we.
$(BUILD)/sketch/$(SKETCH).ino.o: $(SRC_DIR)/$(SKETCH).ino $(SKETCH_HDRS)
	@mkdir -p $(dir $@)
	$(AVR_CXX) $(AVR_CXXFLAGS) -include Arduino.h -x c++ -c $< -o $@

# Sketch objects first, the core as an archive (only what is referenced is linked: the
# core's HardwareSerial, whose USART0 vectors would clash with ours, is not), libm last.
# The tables are read with pgm_read_* (LPM), which reaches the first 64 KB of flash only:
# the linker puts PROGMEM data first, so its end (__ctors_start) must stay below 0x10000.
$(BUILD)/$(SKETCH).elf: $(SKETCH_OBJS) $(BUILD)/core.a
	$(AVR_CC) $(AVR_LDFLAGS) -o $@.tmp $(SKETCH_OBJS) $(BUILD)/core.a -lm
	@end=$$(avr-nm $@.tmp | awk '/ __ctors_start$$/{print $$1}'); \
	  if [ -z "$$end" ] || [ $$((0x$$end)) -ge 65536 ]; then \
	    echo "PROGMEM data ends at 0x$$end: beyond the 64 KB that pgm_read_* reaches" >&2; exit 1; fi
	mv $@.tmp $@

$(BUILD)/$(SKETCH).hex: $(BUILD)/$(SKETCH).elf
	$(AVR_OBJCOPY) -O ihex -R .eeprom $< $@

# flash = .text + .data (initialisers), RAM = .data + .bss + .noinit (static; the stack
# uses the rest of the 8 KB).
size: $(BUILD)/$(SKETCH).elf
	@$(AVR_SIZE) -A $< | awk '/^\.text/{t=$$2} /^\.data/{d=$$2} /^\.bss/{b=$$2} /^\.noinit/{n=$$2} \
	  END {printf "flash: %d bytes of 253952 (%.1f%%)\nRAM:   %d bytes of 8192 (%.1f%%) static\n", \
	  t+d, 100*(t+d)/253952, d+b+n, 100*(d+b+n)/8192; \
	  printf "{\"flash_bytes\": %d, \"ram_bytes\": %d}\n", t+d, d+b+n > "$(BUILD)/size.json"}'

host: $(HOST_LIB)

$(HOST_LIB): $(HOST_SRCS) $(SKETCH_HDRS)
	@mkdir -p $(dir $@)
	g++ -std=c++11 -O2 -Wall -Wextra -fPIC -shared -o $@ $(HOST_SRCS)

sim: $(SIM_BIN)

$(SIM_BIN): sim/pfpa_sim.c $(SRC_DIR)/protocol_gen.h
	@mkdir -p $(dir $@)
	gcc -std=gnu11 -O2 -Wall -o $@ $< $$(pkg-config --cflags --libs simavr) -lelf -lm

check: all host sim
	./$(SIM_BIN) --elf $(BUILD)/$(SKETCH).elf --seconds $(SIM_SECONDS) \
	    --size-json $(BUILD)/size.json --report $(BUILD)/report.json

# the link under overload (issue 12): bursts, noise, loopback, the clean-rate sweep
link-check: all sim
	./$(SIM_BIN) --elf $(BUILD)/$(SKETCH).elf --link-stress $(BUILD)/link_report.json

header:
	cd .. && $(PYTHON) -m pfpa_blocks.rig.protocol --header firmware/$(SRC_DIR)/protocol_gen.h

profile: all sim
	$(PYTHON) tools/profile_tick.py

PORT ?= /dev/ttyACM0
upload: $(BUILD)/$(SKETCH).hex
	@command -v avrdude >/dev/null || { echo "avrdude not found: apt-get install avrdude, or upload pfpa_rig/pfpa_rig.ino from the Arduino IDE" >&2; exit 1; }
	avrdude -p atmega2560 -c wiring -P $(PORT) -b 115200 -D -U flash:w:$<:i

clean:
	rm -rf $(BUILD)
