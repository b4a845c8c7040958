# Firmware-in-the-loop harness: the real firmware ELF in simavr, its UART0 on a pty.
#
#   make -C firmware/fil        build/pfpa_fil (needs the ELF: make -C firmware)
#   make -C firmware/fil clean
#
# Used by pfpa_blocks.rig.fil (connect("fil")), which builds it on demand.

FW_DIR  := ..
ELF     := $(FW_DIR)/build/pfpa_rig.elf
BUILD   := build
BIN     := $(BUILD)/pfpa_fil

.PHONY: all elf clean

all: $(BIN) $(ELF)

$(BIN): pfpa_fil.c
	@mkdir -p $(BUILD)
	gcc -std=gnu11 -O2 -Wall -Wextra -o $@ $< $$(pkg-config --cflags --libs simavr) -lelf

$(ELF):
	$(MAKE) -C $(FW_DIR)

elf:
	$(MAKE) -C $(FW_DIR)

clean:
	rm -rf $(BUILD)
