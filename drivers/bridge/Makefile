# make test    builds and runs the encoder test against docs/protocol-vectors.json (any C99 compiler)
# make bridge  builds hapticalign_bridge against OpenHaptics (needs the SDK: HD headers and libHD)
#              e.g. make bridge OH_INCLUDE=/opt/OpenHaptics/Developer/3.4-0/include OH_LIB=/usr/lib
# make stub-bridge  builds the same source against hdstub/ (a scripted stub of the HD API: libHD.so
#              in $(BUILD)/hdstub) into $(BUILD)/hapticalign_bridge_stub; what the tests run
# make hmac-tool   $(BUILD)/ha_hmac_tool: the bridge's HMAC-SHA256 on the command line (the tests'
#              RFC 4231 check)
# Windows, cross-built with MinGW-w64 (Debian: gcc-mingw-w64-x86-64):
# make win-bridge  $(BUILD)/win/hapticalign_bridge.exe against the OpenHaptics SDK's Windows library
#              (OH_WIN_INCLUDE, OH_WIN_LIB: the SDK's include and lib/x64 folders, hd.lib) [not tried here]
# make win-stub-bridge  the same source against hdstub/ built as $(BUILD)/win/HD.dll the same way:
#              $(BUILD)/win/hapticalign_bridge_stub.exe, which the tests run under Wine
# make win-hmac-tool    $(BUILD)/win/ha_hmac_tool.exe
CC ?= cc
CFLAGS ?= -std=c99 -O2 -Wall -Wextra -D_POSIX_C_SOURCE=200809L
BUILD ?= build
VECTORS ?= ../../docs/protocol-vectors.json
OH_INCLUDE ?= /usr/include
OH_LIB ?= /usr/lib
# the bridge needs C11 atomics and cfmakeraw
BRIDGE_CFLAGS ?= -std=c11 -O2 -Wall -Wextra -D_DEFAULT_SOURCE
MINGW_CC ?= x86_64-w64-mingw32-gcc
WIN_CFLAGS ?= -std=c11 -O2 -Wall -Wextra
OH_WIN_INCLUDE ?= include
OH_WIN_LIB ?= lib
# everything but the C runtime static: the .exe needs only HD.dll beside it (and Windows' own DLLs)
WIN_LIBS = -static -lws2_32 -lbcrypt
# the output side and the keyed link, shared by every build of the bridge
BRIDGE_SRC = hapticalign_bridge.c frame_encoder.c bridge_platform.c bridge_tcp.c link_auth.c hmac_sha256.c
BRIDGE_HDR = frame_encoder.h bridge_platform.h bridge_tcp.h link_auth.h hmac_sha256.h

.PHONY: test bridge stub-bridge hmac-tool win-bridge win-stub-bridge win-hmac-tool clean

$(BUILD):
	mkdir -p $(BUILD)

$(BUILD)/test_frame_encoder: test_frame_encoder.c frame_encoder.c frame_encoder.h | $(BUILD)
	$(CC) $(CFLAGS) -o $@ test_frame_encoder.c frame_encoder.c

test: $(BUILD)/test_frame_encoder
	$(abspath $(BUILD))/test_frame_encoder $(VECTORS)

bridge: $(BUILD)/hapticalign_bridge

$(BUILD)/hapticalign_bridge: $(BRIDGE_SRC) $(BRIDGE_HDR) | $(BUILD)
	$(CC) $(BRIDGE_CFLAGS) -I$(OH_INCLUDE) -o $@ $(BRIDGE_SRC) -L$(OH_LIB) -lHD -lpthread -lrt

stub-bridge: $(BUILD)/hapticalign_bridge_stub

$(BUILD)/hdstub/libHD.so: hdstub/hdstub.c hdstub/HD/hd.h | $(BUILD)
	mkdir -p $(BUILD)/hdstub
	$(CC) $(BRIDGE_CFLAGS) -fPIC -shared -Ihdstub -o $@ hdstub/hdstub.c -lpthread

# the bridge source unchanged, linked with -lHD exactly as against the SDK, only the paths differ
$(BUILD)/hapticalign_bridge_stub: $(BRIDGE_SRC) $(BRIDGE_HDR) $(BUILD)/hdstub/libHD.so
	$(CC) $(BRIDGE_CFLAGS) -Ihdstub -o $@ $(BRIDGE_SRC) -L$(abspath $(BUILD))/hdstub \
		-Wl,-rpath,$(abspath $(BUILD))/hdstub -lHD -lpthread -lrt

hmac-tool: $(BUILD)/ha_hmac_tool

$(BUILD)/ha_hmac_tool: ha_hmac_tool.c hmac_sha256.c hmac_sha256.h | $(BUILD)
	$(CC) $(CFLAGS) -o $@ ha_hmac_tool.c hmac_sha256.c

win-bridge: $(BUILD)/win/hapticalign_bridge.exe

$(BUILD)/win/hapticalign_bridge.exe: $(BRIDGE_SRC) $(BRIDGE_HDR)
	mkdir -p $(BUILD)/win
	$(MINGW_CC) $(WIN_CFLAGS) -I$(OH_WIN_INCLUDE) -o $@ $(BRIDGE_SRC) $(OH_WIN_LIB)/hd.lib $(WIN_LIBS)

win-stub-bridge: $(BUILD)/win/hapticalign_bridge_stub.exe

# the stub as a DLL with its import library, as the SDK ships hd.dll with hd.lib (linked by path:
# -static would look for a static libHD.a)
$(BUILD)/win/HD.dll: hdstub/hdstub.c hdstub/HD/hd.h
	mkdir -p $(BUILD)/win
	$(MINGW_CC) $(WIN_CFLAGS) -shared -Ihdstub -o $@ hdstub/hdstub.c -Wl,--out-implib,$(BUILD)/win/libHD.dll.a \
		-static -lpthread -lwinmm

$(BUILD)/win/hapticalign_bridge_stub.exe: $(BRIDGE_SRC) $(BRIDGE_HDR) $(BUILD)/win/HD.dll
	$(MINGW_CC) $(WIN_CFLAGS) -Ihdstub -o $@ $(BRIDGE_SRC) $(BUILD)/win/libHD.dll.a $(WIN_LIBS)

win-hmac-tool: $(BUILD)/win/ha_hmac_tool.exe

$(BUILD)/win/ha_hmac_tool.exe: ha_hmac_tool.c hmac_sha256.c hmac_sha256.h
	mkdir -p $(BUILD)/win
	$(MINGW_CC) $(WIN_CFLAGS) -o $@ ha_hmac_tool.c hmac_sha256.c -static

clean:
	rm -rf $(BUILD)
