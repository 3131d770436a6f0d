"""Line-based phoneme files (HTK/Festival .lab, TSV/CSV, .pho) are streamed: every line ending
and encoding still reads, errors still name the line, and memory grows with the phones read,
not with several copies of the file's text."""

from __future__ import annotations

import tracemalloc

import pytest

from app.errors import InputFileError
from app.io import phoneme_files as pf

HTK = "0 1000000 sil\n1000000 2500000 p\n2500000 4000000 aa\n4000000 5000000 sil\n"


@pytest.mark.parametrize("newline", ["\n", "\r\n", "\r"])
def test_every_line_ending_reads_the_same(tmp_path, newline):
    p = tmp_path / "a.lab"
    p.write_bytes(HTK.replace("\n", newline).encode())
    track = pf.read_lab(p)
    assert track.labels() == ["SIL", "P", "AA", "SIL"]
    assert track.phones[2].start == pytest.approx(0.25)


def test_byte_order_marks(tmp_path):
    p = tmp_path / "bom.lab"
    p.write_bytes(b"\xef\xbb\xbf" + HTK.encode())
    assert pf.read_lab(p).labels()[1] == "P"
    p16 = tmp_path / "utf16.lab"
    p16.write_bytes(HTK.encode("utf-16"))
    assert pf.read_lab(p16).labels()[2] == "AA"


def test_festival_header_and_errors_name_the_line(tmp_path):
    p = tmp_path / "f.lab"
    p.write_text("separator ;\nnfields 1\nsignal some name here\n#\n0.1 125 pau\n0.25 125 p\n"
                 "0.4 125 aa\n")
    assert pf.read_lab(p).labels() == ["SIL", "P", "AA"]
    bad = tmp_path / "bad.lab"
    bad.write_text(HTK + "5000000 6000000\n")
    with pytest.raises(InputFileError, match=r"bad\.lab:5: .*start end label"):
        pf.read_lab(bad)
    first = tmp_path / "first.lab"  # a broken first line of an HTK file is still reported
    first.write_text("hello world\n" + HTK)
    with pytest.raises(InputFileError, match=r"first\.lab:1: .*transcript"):
        pf.read_lab(first)
    enc = tmp_path / "latin1.lab"
    enc.write_bytes(HTK.encode() + "5000000 6000000 \xe9\n".encode("latin-1"))
    with pytest.raises(InputFileError, match=r"latin1\.lab:5: not UTF-8 text"):
        pf.read_lab(enc)


@pytest.mark.parametrize("content", [b"", b"   \n\n \r\n"])
def test_empty_files(tmp_path, content):
    for name, reader in (("e.lab", pf.read_lab), ("e.tsv", pf.read_table),
                         ("e.pho", pf.read_pho)):
        p = tmp_path / name
        p.write_bytes(content)
        with pytest.raises(InputFileError, match="empty"):
            reader(p)


def test_table_and_pho_stream_too(tmp_path):
    t = tmp_path / "a.csv"
    t.write_text("# comment\nphone,start,end\r\nsil,0,0.1\r\np,0.1,0.2\r\naa,0.2,0.35\r\n")
    assert pf.read_table(t).labels() == ["SIL", "P", "AA"]
    bad = tmp_path / "b.tsv"
    bad.write_text("start\tend\tphone\n0\t0.1\tsil\n0.1\n")
    with pytest.raises(InputFileError, match=r"b\.tsv:3: expected 3 columns"):
        pf.read_table(bad)
    pho = tmp_path / "a.pho"
    pho.write_text("; c\r_ 100\rp 80 50 120\raa 150\r")
    assert pf.read_pho(pho).labels()[:2] == ["SIL", "P"] and len(pf.read_pho(pho).phones) == 3


def test_memory_grows_with_the_phones_not_the_text(tmp_path):
    """20 000 phones: the reader's peak Python memory (tracemalloc) stays under 320 bytes per
    phone (measured: 163, the phones themselves take about 110); before streaming it held the
    file's bytes and text, its lines, a row per line, the items, the expanded phones and the
    track at once (measured: 3 356 bytes per phone)."""
    n = 20_000
    labels = ["p", "aa", "t", "iy", "s", "sil"]
    lines, t = [], 0
    for k in range(n):
        lines.append(f"{t} {t + 400000} {labels[k % len(labels)]}\n")
        t += 400000
    p = tmp_path / "long.lab"
    p.write_text("".join(lines))
    pf.read_lab(p)  # warm caches (label tables)
    tracemalloc.start()
    try:
        track = pf.read_lab(p)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert len(track.phones) == n
    assert peak / n < 320, f"{peak / n:.0f} bytes per phone"
