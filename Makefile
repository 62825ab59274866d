# The README's two commands are the contract on a fresh machine: `make demo` and `make test`.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
PIP := $(VENV)/bin/pip
STAMP := $(VENV)/.installed

.PHONY: setup demo test bench clean

$(STAMP): pyproject.toml setup.py
	$(PYTHON) -m venv $(VENV)
	$(PIP) install -q --upgrade pip
	# torch first and exactly this version: the CPU build on disk. Any other spec pulls a multi-GB CUDA build.
	$(PIP) install -q torch==2.13.0
	$(PIP) install -q -e '.[train,bench,test]'
	touch $(STAMP)

setup: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/hapticalign demo

# Two workers, one a core: most of the suite is end-to-end runs in real time, waiting on scripted
# presses, and the simulated devices cost what hardware costs, so two runs share the machine.
test: $(STAMP)
	bash tests/provision.sh
	$(PY) -m pytest -q -n 2

bench: $(STAMP)
	$(VENV)/bin/hapticalign bench accuracy --quick

clean:
	rm -rf $(VENV) build *.egg-info

# ---- lab workstation service (docs/service.md) -------------------------------------------------
# sudo make install STATION=lab1: a venv at SVC_PREFIX with the daemon (no torch), `hapticalign` on
# PATH, the groups (sysusers.d), the units (daemon, bridge + its socket), the udev rules,
# /etc/hapticalign/<station>.toml (kept if it exists; [device] url = the bridge's socket), the
# station's zenoh keys (kept if they exist), the bridge if the OpenHaptics SDK is there, and the
# lab TLS zenoh sample. install-files / install-keys alone are DESTDIR-aware (the tests stage them
# into a temp root: nothing is reloaded or created on the host then).
STATION ?= default
SVC_PREFIX ?= /opt/hapticalign
DESTDIR ?=
SVC_UNITDIR ?= /etc/systemd/system
SVC_UDEVDIR ?= /etc/udev/rules.d
SVC_CONFDIR ?= /etc/hapticalign
SVC_BINDIR ?= /usr/local/bin
SVC_SYSUSERSDIR ?= /usr/lib/sysusers.d
KEYS_GROUP ?= hapticalign-xr
# the hapticalign that writes the keys: the installed one (tests: this checkout's)
HAPTICALIGN ?= $(DESTDIR)$(SVC_PREFIX)/bin/hapticalign
OH_INCLUDE ?= /usr/include
OH_LIB ?= /usr/lib
BRIDGE_BUILD ?= $(CURDIR)/build/bridge

.PHONY: install install-venv install-groups install-files install-keys install-bridge

install: install-venv install-groups install-files install-keys install-bridge
	@if [ -z "$(DESTDIR)" ] && command -v systemctl >/dev/null; then systemctl daemon-reload; fi
	@if [ -z "$(DESTDIR)" ] && command -v udevadm >/dev/null; then udevadm control --reload && udevadm trigger --subsystem-match=tty --subsystem-match=hidraw; fi
	@echo "next: hapticalign config check $(SVC_CONFDIR)/$(STATION).toml, then:"
	@echo "      systemctl enable --now hapticalign-bridge@$(STATION).socket hapticalign@$(STATION).service"
	@echo "      XR apps and operators: usermod -aG $(KEYS_GROUP) USER; they use $(SVC_CONFDIR)/keys/$(STATION)/client.json5"

install-venv:
	$(PYTHON) -m venv $(DESTDIR)$(SVC_PREFIX)
	$(DESTDIR)$(SVC_PREFIX)/bin/pip install -q --upgrade pip
	$(DESTDIR)$(SVC_PREFIX)/bin/pip install -q .

install-groups:
	install -d $(DESTDIR)$(SVC_SYSUSERSDIR)
	install -m 0644 systemd/hapticalign.sysusers $(DESTDIR)$(SVC_SYSUSERSDIR)/hapticalign.conf
	@if [ -z "$(DESTDIR)" ]; then systemd-sysusers $(SVC_SYSUSERSDIR)/hapticalign.conf 2>/dev/null || \
		{ groupadd -f --system hapticalign && groupadd -f --system hapticalign-xr; }; fi

install-files:
	install -d $(DESTDIR)$(SVC_UNITDIR) $(DESTDIR)$(SVC_UDEVDIR) $(DESTDIR)$(SVC_CONFDIR) $(DESTDIR)$(SVC_PREFIX)/share/doc/hapticalign $(DESTDIR)$(SVC_BINDIR)
	for u in hapticalign@.service hapticalign-bridge@.service hapticalign-bridge@.socket; do \
		sed 's#/opt/hapticalign/#$(SVC_PREFIX)/#g' systemd/$$u > $(DESTDIR)$(SVC_UNITDIR)/$$u && chmod 0644 $(DESTDIR)$(SVC_UNITDIR)/$$u; done
	install -m 0644 systemd/99-hapticalign-touch.rules $(DESTDIR)$(SVC_UDEVDIR)/99-hapticalign-touch.rules
	sed 's#@STATION@#$(STATION)#g' systemd/99-hapticalign-station.rules.in > $(DESTDIR)$(SVC_UDEVDIR)/99-hapticalign-$(STATION).rules
	chmod 0644 $(DESTDIR)$(SVC_UDEVDIR)/99-hapticalign-$(STATION).rules
	test -e $(DESTDIR)$(SVC_CONFDIR)/$(STATION).toml || { sed 's#^url = ""$$#url = "unix:///run/hapticalign/$(STATION)/touch.sock"#' \
		systemd/hapticalign.toml > $(DESTDIR)$(SVC_CONFDIR)/$(STATION).toml && chmod 0644 $(DESTDIR)$(SVC_CONFDIR)/$(STATION).toml; }
	install -m 0644 systemd/zenoh-lab-tls.json5 $(DESTDIR)$(SVC_CONFDIR)/zenoh-lab-tls.json5.sample
	install -m 0644 docs/service.md $(DESTDIR)$(SVC_PREFIX)/share/doc/hapticalign/service.md
	ln -sfn $(SVC_PREFIX)/bin/hapticalign $(DESTDIR)$(SVC_BINDIR)/hapticalign

install-keys:
	install -d -m 0755 $(DESTDIR)$(SVC_CONFDIR)/keys
	$(HAPTICALIGN) keys --station $(STATION) --dir $(DESTDIR)$(SVC_CONFDIR)/keys/$(STATION) --group $(KEYS_GROUP)

install-bridge:
	@if [ -f "$(OH_INCLUDE)/HD/hd.h" ]; then \
		$(MAKE) -C drivers/bridge bridge BUILD=$(BRIDGE_BUILD) OH_INCLUDE=$(OH_INCLUDE) OH_LIB=$(OH_LIB) && \
		install -D -m 0755 $(BRIDGE_BUILD)/hapticalign_bridge $(DESTDIR)$(SVC_PREFIX)/bin/hapticalign_bridge; \
	else echo "no OpenHaptics SDK at $(OH_INCLUDE)/HD/hd.h: the bridge is not built (make install OH_INCLUDE=... OH_LIB=...)"; fi
