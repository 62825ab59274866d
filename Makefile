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

test: $(STAMP)
	$(PY) -m pytest -q

bench: $(STAMP)
	$(VENV)/bin/hapticalign bench accuracy --quick

clean:
	rm -rf $(VENV) build *.egg-info

# ---- lab workstation service (docs/service.md) -------------------------------------------------
# sudo make install STATION=lab1: a venv at SVC_PREFIX with the daemon (no torch), the unit, the
# udev rule, /etc/hapticalign/<station>.toml (kept if it exists) and the lab TLS zenoh sample.
# install-files alone copies only the files (DESTDIR-aware; the tests stage it into a temp root).
STATION ?= default
SVC_PREFIX ?= /opt/hapticalign
DESTDIR ?=
SVC_UNITDIR ?= /etc/systemd/system
SVC_UDEVDIR ?= /etc/udev/rules.d
SVC_CONFDIR ?= /etc/hapticalign

.PHONY: install install-venv install-files

install: install-venv install-files
	@if [ -z "$(DESTDIR)" ] && command -v systemctl >/dev/null; then systemctl daemon-reload; fi
	@if [ -z "$(DESTDIR)" ] && command -v udevadm >/dev/null; then udevadm control --reload && udevadm trigger --subsystem-match=tty --subsystem-match=hidraw; fi
	@echo "next: edit $(SVC_CONFDIR)/$(STATION).toml ([device] url), then: systemctl enable --now hapticalign@$(STATION).service"

install-venv:
	$(PYTHON) -m venv $(DESTDIR)$(SVC_PREFIX)
	$(DESTDIR)$(SVC_PREFIX)/bin/pip install -q --upgrade pip
	$(DESTDIR)$(SVC_PREFIX)/bin/pip install -q .

install-files:
	install -d $(DESTDIR)$(SVC_UNITDIR) $(DESTDIR)$(SVC_UDEVDIR) $(DESTDIR)$(SVC_CONFDIR) $(DESTDIR)$(SVC_PREFIX)/share/doc/hapticalign
	sed 's#/opt/hapticalign/#$(SVC_PREFIX)/#g' systemd/hapticalign@.service > $(DESTDIR)$(SVC_UNITDIR)/hapticalign@.service
	chmod 0644 $(DESTDIR)$(SVC_UNITDIR)/hapticalign@.service
	install -m 0644 systemd/99-hapticalign-touch.rules $(DESTDIR)$(SVC_UDEVDIR)/99-hapticalign-touch.rules
	test -e $(DESTDIR)$(SVC_CONFDIR)/$(STATION).toml || install -m 0644 systemd/hapticalign.toml $(DESTDIR)$(SVC_CONFDIR)/$(STATION).toml
	install -m 0644 systemd/zenoh-lab-tls.json5 $(DESTDIR)$(SVC_CONFDIR)/zenoh-lab-tls.json5.sample
	install -m 0644 docs/service.md $(DESTDIR)$(SVC_PREFIX)/share/doc/hapticalign/service.md
