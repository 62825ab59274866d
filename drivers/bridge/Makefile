# make test    builds and runs the encoder test against docs/protocol-vectors.json (any C99 compiler)
# make bridge  builds hapticalign_bridge against OpenHaptics (needs the SDK: HD headers and libHD)
#              e.g. make bridge OH_INCLUDE=/opt/OpenHaptics/Developer/3.4-0/include OH_LIB=/usr/lib
# make stub-bridge  builds the same source against hdstub/ (a scripted stub of the HD API: libHD.so
#              in $(BUILD)/hdstub) into $(BUILD)/hapticalign_bridge_stub; what the tests run
CC ?= cc
CFLAGS ?= -std=c99 -O2 -Wall -Wextra -D_POSIX_C_SOURCE=200809L
BUILD ?= build
VECTORS ?= ../../docs/protocol-vectors.json
OH_INCLUDE ?= /usr/include
OH_LIB ?= /usr/lib
# the bridge needs C11 atomics and cfmakeraw
BRIDGE_CFLAGS ?= -std=c11 -O2 -Wall -Wextra -D_DEFAULT_SOURCE

.PHONY: test bridge stub-bridge clean

$(BUILD):
	mkdir -p $(BUILD)

$(BUILD)/test_frame_encoder: test_frame_encoder.c frame_encoder.c frame_encoder.h | $(BUILD)
	$(CC) $(CFLAGS) -o $@ test_frame_encoder.c frame_encoder.c

test: $(BUILD)/test_frame_encoder
	$(abspath $(BUILD))/test_frame_encoder $(VECTORS)

bridge: $(BUILD)/hapticalign_bridge

$(BUILD)/hapticalign_bridge: hapticalign_bridge.c frame_encoder.c frame_encoder.h | $(BUILD)
	$(CC) $(BRIDGE_CFLAGS) -I$(OH_INCLUDE) -o $@ hapticalign_bridge.c frame_encoder.c -L$(OH_LIB) -lHD -lpthread -lrt

stub-bridge: $(BUILD)/hapticalign_bridge_stub

$(BUILD)/hdstub/libHD.so: hdstub/hdstub.c hdstub/HD/hd.h | $(BUILD)
	mkdir -p $(BUILD)/hdstub
	$(CC) $(BRIDGE_CFLAGS) -fPIC -shared -Ihdstub -o $@ hdstub/hdstub.c -lpthread

# the bridge source unchanged, linked with -lHD exactly as against the SDK, only the paths differ
$(BUILD)/hapticalign_bridge_stub: hapticalign_bridge.c frame_encoder.c frame_encoder.h $(BUILD)/hdstub/libHD.so
	$(CC) $(BRIDGE_CFLAGS) -Ihdstub -o $@ hapticalign_bridge.c frame_encoder.c -L$(abspath $(BUILD))/hdstub \
		-Wl,-rpath,$(abspath $(BUILD))/hdstub -lHD -lpthread -lrt

clean:
	rm -rf $(BUILD)
