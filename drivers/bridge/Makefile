# make test    builds and runs the encoder test against docs/protocol-vectors.json (any C99 compiler)
# make bridge  builds hapticalign_bridge against OpenHaptics (needs the SDK: HD headers and libHD)
#              e.g. make bridge OH_INCLUDE=/opt/OpenHaptics/Developer/3.4-0/include OH_LIB=/usr/lib
CC ?= cc
CFLAGS ?= -std=c99 -O2 -Wall -Wextra -D_POSIX_C_SOURCE=200809L
BUILD ?= build
VECTORS ?= ../../docs/protocol-vectors.json
OH_INCLUDE ?= /usr/include
OH_LIB ?= /usr/lib
# the bridge needs C11 atomics and cfmakeraw
BRIDGE_CFLAGS ?= -std=c11 -O2 -Wall -Wextra -D_DEFAULT_SOURCE

.PHONY: test bridge clean

$(BUILD):
	mkdir -p $(BUILD)

$(BUILD)/test_frame_encoder: test_frame_encoder.c frame_encoder.c frame_encoder.h | $(BUILD)
	$(CC) $(CFLAGS) -o $@ test_frame_encoder.c frame_encoder.c

test: $(BUILD)/test_frame_encoder
	$(abspath $(BUILD))/test_frame_encoder $(VECTORS)

bridge: $(BUILD)/hapticalign_bridge

$(BUILD)/hapticalign_bridge: hapticalign_bridge.c frame_encoder.c frame_encoder.h | $(BUILD)
	$(CC) $(BRIDGE_CFLAGS) -I$(OH_INCLUDE) -o $@ hapticalign_bridge.c frame_encoder.c -L$(OH_LIB) -lHD -lpthread -lrt

clean:
	rm -rf $(BUILD)
