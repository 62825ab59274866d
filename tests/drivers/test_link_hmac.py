"""HMAC-SHA256 on both sides of the keyed link against RFC 4231's published test vectors
(section 4: test cases 1 to 7, keys, data and HMAC-SHA-256 results typed in from the RFC).

The bridge's C implementation (drivers/bridge/hmac_sha256.c, no library) runs through
ha_hmac_tool; the daemon's is Python's ``hmac`` (drivers/link_auth.py)."""
import subprocess

import pytest

from hapticalign.drivers.link_auth import TAG_SIZE, hmac_sha256
from support.bridge import BRIDGE_DIR, needs_cc

# (test case, key hex, data hex, HMAC-SHA-256 hex); case 5's result is the RFC's 128-bit truncation
RFC4231 = [
    (1, "0b0b0b0b0b0b0b0b0b0b0b0b0b0b0b0b0b0b0b0b", "4869205468657265",
     "b0344c61d8db38535ca8afceaf0bf12b881dc200c9833da726e9376c2e32cff7"),
    (2, "4a656665", "7768617420646f2079612077616e7420666f72206e6f7468696e673f",
     "5bdcc146bf60754e6a042426089575c75a003f089d2739839dec58b964ec3843"),
    (3, "aaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaa",
     "dddddddddddddddddddddddddddddddddddddddddddddddddddddddddddddddddddddddddddddddddddddddddddddddddddd",
     "773ea91e36800e46854db8ebd09181a72959098b3ef8c122d9635514ced565fe"),
    (4, "0102030405060708090a0b0c0d0e0f10111213141516171819",
     "cdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcd",
     "82558a389a443c0ea4cc819899f2083a85f0faa3e578f8077a2e3ff46729665b"),
    (5, "0c0c0c0c0c0c0c0c0c0c0c0c0c0c0c0c0c0c0c0c", "546573742057697468205472756e636174696f6e",
     "a3b6167473100ee06e0c796c2955552b"),
    (6, "aa" * 131,
     "54657374205573696e67204c6172676572205468616e20426c6f636b2d53697a65204b6579202d2048617368204b6579204669727374",
     "60e431591ee0b67f0d8a26aacbf5b77f8e0bc6213728c5140546040f0ee37f54"),
    (7, "aa" * 131,
     "5468697320697320612074657374207573696e672061206c6172676572207468616e20626c6f636b2d73697a65206b6579"
     "20616e642061206c6172676572207468616e20626c6f636b2d73697a6520646174612e20546865206b6579206e6565"
     "647320746f20626520686173686564206265666f7265206265696e6720757365642062792074686520484d414320616c"
     "676f726974686d2e",
     "9b09ffa71b942fcb27635fbcd5b0e944bfdc63644f0713938a7f51535c3a35e2"),
]


@pytest.fixture(scope="module")
def c_tool(tmp_path_factory):
    build = tmp_path_factory.mktemp("hmac-build")
    r = subprocess.run(["make", "-s", "-C", str(BRIDGE_DIR), "hmac-tool", f"BUILD={build}"], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    return build / "ha_hmac_tool"


@pytest.mark.parametrize("case,key,data,expected", RFC4231, ids=[f"case{c[0]}" for c in RFC4231])
def test_python_hmac_matches_rfc4231(case, key, data, expected):
    assert hmac_sha256(bytes.fromhex(key), bytes.fromhex(data)).hex()[: len(expected)] == expected


@needs_cc
@pytest.mark.parametrize("case,key,data,expected", RFC4231, ids=[f"case{c[0]}" for c in RFC4231])
def test_c_hmac_matches_rfc4231(c_tool, case, key, data, expected):
    r = subprocess.run([str(c_tool), key, data], capture_output=True, text=True, timeout=10)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip()[: len(expected)] == expected


def test_the_link_tag_is_the_rfc_truncation():
    # the link keeps the first 128 bits, as RFC 4231 case 5 truncates
    assert TAG_SIZE * 2 == len(RFC4231[4][3])


@needs_cc
def test_c_tool_names_a_bad_argument(c_tool):
    r = subprocess.run([str(c_tool), "0b0", "00"], capture_output=True, text=True, timeout=10)
    assert r.returncode == 2 and "KEY_HEX has an odd number of hex digits" in r.stderr
    r = subprocess.run([str(c_tool), "00", "zz"], capture_output=True, text=True, timeout=10)
    assert r.returncode == 2 and "MESSAGE_HEX is not hex" in r.stderr
