# Build the reference rig guard against the codec generated from the DBC.
#   make -C hw/c          generate the codec, build libbbw_rig_guard.so and the example
#   make -C hw/c run      ... and run the example (CRC check value and a short command stream)
#   make -C hw/c test     run tests/rig/test_c_reference.py (the C guard against the Python reference)
# Everything generated goes to build/hw-c/ at the top of the repository (git-ignored).
ROOT    := $(abspath $(dir $(lastword $(MAKEFILE_LIST)))/../..)
PY      ?= $(ROOT)/.venv/bin/python
DBC     ?= $(ROOT)/hw/pedal_rig.dbc
OUT     ?= $(ROOT)/build/hw-c
CC      ?= gcc
CFLAGS  ?= -std=c99 -Wall -Wextra -Werror -O2
SRC     := $(ROOT)/hw/c

.PHONY: all run test clean
all: $(OUT)/libbbw_rig_guard.so $(OUT)/example_tick

$(OUT)/pedal_rig.c $(OUT)/pedal_rig.h: $(DBC)
	mkdir -p $(OUT)
	$(PY) -m cantools generate_c_source --database-name pedal_rig --use-round $(DBC) -o $(OUT)

$(OUT)/libbbw_rig_guard.so: $(SRC)/bbw_rig_guard.c $(SRC)/bbw_rig_guard.h $(OUT)/pedal_rig.c
	$(CC) $(CFLAGS) -shared -fPIC -I$(SRC) -I$(OUT) $(SRC)/bbw_rig_guard.c $(OUT)/pedal_rig.c -o $@ -lm

$(OUT)/example_tick: $(SRC)/example_tick.c $(SRC)/bbw_rig_guard.c $(SRC)/bbw_rig_guard.h $(OUT)/pedal_rig.c
	$(CC) $(CFLAGS) -I$(SRC) -I$(OUT) $(SRC)/example_tick.c $(SRC)/bbw_rig_guard.c $(OUT)/pedal_rig.c -o $@ -lm

run: $(OUT)/example_tick
	$(OUT)/example_tick

test:
	cd $(ROOT) && CI=true $(PY) -m pytest -q tests/rig/test_c_reference.py

clean:
	rm -rf $(OUT)
