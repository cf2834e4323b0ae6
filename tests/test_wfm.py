"""The wfm reader: the real CANDIDE-3 file, a hand-written file, malformed
variants derived from the real text, and fuzzing (nothing but
WfmFormatError may escape)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from glaam.candide.wfm import FAPU_NAMES, Wireframe, decode_wfm_bytes, parse_wfm, read_wfm
from glaam.errors import GlaamError, WfmFormatError

try:
    from tests._data import (
        CANDIDE_PATH, SKIP_REASON, candide_bytes, candide_lines, candide_path,
        candide_text, data_line_labels, data_lines, fap_tags, same_wireframe, unit_block,
    )
except ImportError:  # tests/ is on sys.path itself (no tests/__init__.py)
    from _data import (
        CANDIDE_PATH, SKIP_REASON, candide_bytes, candide_lines, candide_path,
        candide_text, data_line_labels, data_lines, fap_tags, same_wireframe, unit_block,
    )

needs_candide = pytest.mark.skipif(not CANDIDE_PATH.is_file(), reason=SKIP_REASON)

FUZZ = settings(
    max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)


def join(lines: list[str]) -> str:
    return "\n".join(lines) + "\n" if lines else ""


def expect_error(text: str, line: int, *fragments: str) -> WfmFormatError:
    """parse_wfm(text) must fail at ``line`` with all ``fragments`` in the message."""
    with pytest.raises(WfmFormatError) as info:
        parse_wfm(text, source="bad.wfm")
    err = info.value
    msg = str(err)
    assert err.line == line, msg
    assert err.source == "bad.wfm"
    assert msg.startswith(f"bad.wfm:{line}: expected " if line else "bad.wfm: expected "), msg
    for f in fragments:
        assert f in msg, (f, msg)
    return err


@pytest.fixture(scope="module")
def real() -> Wireframe:
    return read_wfm(candide_path())


# --------------------------------------------------------------------------
# The real file


def test_error_is_a_glaam_error():
    assert issubclass(WfmFormatError, GlaamError)


@needs_candide
def test_real_file_counts(real):
    assert real.vertices.shape == (113, 3) and real.vertices.dtype == np.float64
    assert real.faces.shape == (184, 3) and real.faces.dtype == np.int64
    assert len(real.animation_units) == 70
    assert len(real.shape_units) == 38
    assert real.n_vertices == 113
    assert real.faces.min() >= 0 and real.faces.max() <= 112
    assert real.source == str(CANDIDE_PATH)
    assert np.isfinite(real.vertices).all()


@needs_candide
def test_real_file_values_match_the_text(real):
    rows = data_lines(candide_lines())
    # vertex i is data line 1 + i, face i is data line 2 + 113 + i
    for i in (0, 5, 56, 112):
        assert real.vertices[i].tolist() == [float(t) for t in rows[1 + i][1]]
    for i in (0, 100, 183):
        assert real.faces[i].tolist() == [int(t) for t in rows[2 + 113 + i][1]]
    np.testing.assert_array_equal(real.global_scale, [float(t) for t in rows[-2][1]])
    np.testing.assert_array_equal(real.global_rotation, [float(t) for t in rows[-3][1]])
    np.testing.assert_array_equal(real.global_translation, [float(t) for t in rows[-1][1]])
    assert real.animation_parameters == {} and real.shape_parameters == {}
    assert real.texture_coords == {} and real.texture_file is None


def _scanned_unit_names(what: str) -> list[str]:
    """Names of units, scanned from the text: the first comment of the run of
    comment lines right above each unit's vertex-count line."""
    lines = candide_lines()
    names = []
    for lineno, label in data_line_labels(lines):
        if label.startswith(f"vertices of {what} "):
            i = lineno - 2  # index of the line above
            run = []
            while i >= 0 and lines[i].strip().startswith("#"):
                run.append(lines[i].strip()[1:].strip())
                i -= 1
            names.append(run[-1])
    return names


@needs_candide
def test_real_unit_names(real):
    au_names = [u.name for u in real.animation_units]
    assert au_names == _scanned_unit_names("animation unit")
    assert len(au_names) == 70 and len(set(au_names)) == 70
    su_names = [u.name for u in real.shape_units]
    assert su_names == _scanned_unit_names("shape unit")
    assert len(su_names) == 38
    for name in ("Jaw drop", "Brow lowerer", "Outer brow raiser", "FAP 3 open_jaw"):
        assert name in au_names
    assert "Head height" in su_names


@needs_candide
def test_real_unit_entries_match_the_text(real):
    lines = candide_lines()
    for unit in real.animation_units[:16:3] + real.shape_units[::7]:
        _, entries = unit_block(lines, unit.name)
        assert unit.indices.dtype == np.int64 and unit.displacements.dtype == np.float64
        assert unit.indices.tolist() == [v for v, _ in entries]
        np.testing.assert_array_equal(unit.displacements, np.array([d for _, d in entries]))


@needs_candide
def test_real_fapu_tags(real):
    scanned = fap_tags(candide_lines())
    with_unit = set(range(3, 23)) | set(range(31, 43)) | set(range(51, 65))
    assert {n for n, (_, tag) in scanned.items() if tag} == with_unit
    assert {n for n, (_, tag) in scanned.items() if not tag} == set(range(23, 31))
    by_name = {u.name: u for u in real.animation_units}
    for n, (name, tag) in scanned.items():
        assert by_name[name].fapu == tag, name
    fap_units = [u for u in real.animation_units if u.name.startswith("FAP")]
    assert len(fap_units) == len(scanned) == 20 + 8 + 12 + 14
    for u in real.animation_units:
        if not u.name.startswith("FAP"):
            assert u.fapu is None, u.name
        elif u.fapu is not None:
            assert u.fapu in FAPU_NAMES
    assert {u.fapu for u in fap_units} - {None} == {"MNS", "MW", "ENS", "ES", "IRISD"}


@needs_candide
@pytest.mark.parametrize("fap", [3, 6, 19, 31, 37, 51, 64])
def test_real_fapu_of_single_faps(real, fap):
    name, tag = fap_tags(candide_lines())[fap]
    (unit,) = [u for u in real.animation_units if u.name == name]
    assert tag is not None and unit.fapu == tag


@needs_candide
def test_latin1_and_utf8_decode_identically(real, tmp_path):
    raw = candide_bytes()
    text = raw.decode("latin-1")
    assert "ö" in text  # the author line
    author = next(line for line in text.split("\n") if "Ahlberg <" in line)
    utf8 = text.encode("utf-8")
    assert utf8 != raw
    assert decode_wfm_bytes(raw) == text
    assert decode_wfm_bytes(utf8) == text
    assert decode_wfm_bytes(b"\xef\xbb\xbf" + utf8) == text  # byte-order mark
    assert author in decode_wfm_bytes(utf8) and "Jörgen" in author
    for name, data in (("utf8.wfm", utf8), ("bom.wfm", b"\xef\xbb\xbf" + utf8)):
        p = tmp_path / name
        p.write_bytes(data)
        same_wireframe(read_wfm(p), real)
    same_wireframe(parse_wfm(text), real)


@needs_candide
def test_odd_line_breaks_and_bom_in_text(real):
    text = candide_text()
    # Windows line ends
    same_wireframe(parse_wfm(text.replace("\n", "\r\n")), real)
    # a BOM left in decoded text
    same_wireframe(parse_wfm("\ufeff" + text), real)
    # Latin-1 byte 0x85 (cp1252's ellipsis), form feed and U+2028 inside comments
    # are not line ends: names and structure must not change
    odd = text.replace("# Jaw drop", "# Jaw drop\x85 \x0c \u2028 x", 1)
    w = parse_wfm(odd)
    assert [u.name for u in w.animation_units][6:] == [u.name for u in real.animation_units][6:]
    np.testing.assert_array_equal(w.vertices, real.vertices)


@needs_candide
def test_line_numbers_ignore_unicode_line_separators():
    lines = candide_lines()
    lines[0] += "\x0b\x1c\x85\u2028\u2029"
    first_vertex = data_lines(lines)[1][0]
    lines[first_vertex - 1] = "0.0 0.0 zero"
    expect_error(join(lines), first_vertex, "'x y z' of vertex 0", "zero")


# --------------------------------------------------------------------------
# A hand-written file with every section filled

SMALL = """\
# tiny test face
# VERTEX LIST:
4
0.0 0.0 0.0
1.0 0.0 0.0
0.0 1.0 0.0
0.5 0.5 0.25
# FACE LIST:
2
0 1 3
1 2 3
# ANIMATION UNITS LIST:
3

# Mouth opener
2
0 0.0 -0.1 0.0
3 0.0 0.0 0.05

# FAP 3 open_jaw
# MNS
2
2 0.5 0.0 0.0
2 0.25 1e-1 -2

1
1 1 1 1

# SHAPE UNITS LIST:
1
# Face width
#
2
1 0.2 0.0 0.0
2 -0.2 0.0 0.0

# ANIMATION PARAMETERS:
2
0 0.25
2 -0.5
# SHAPE PARAMETERS:
1
0 1.5
# TEXTURE:
3
0 0.0 1.0
1 1.0 1.0
3 0.5 0.5
textures/face.ppm
# GLOBAL MOTION:
0.1 0.2 0.3
1.0 2.0 3.0
4.0 5.0 6.0
# END OF FILE
"""


def test_small_file_every_field():
    w = parse_wfm(SMALL, source="small.wfm")
    assert w.source == "small.wfm"
    np.testing.assert_array_equal(
        w.vertices, [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0.5, 0.5, 0.25]]
    )
    assert w.vertices.dtype == np.float64 and w.n_vertices == 4
    assert w.faces.tolist() == [[0, 1, 3], [1, 2, 3]] and w.faces.dtype == np.int64

    a, b, c = w.animation_units
    assert (a.name, a.fapu) == ("Mouth opener", None)
    assert a.indices.tolist() == [0, 3]
    np.testing.assert_array_equal(a.displacements, [[0, -0.1, 0], [0, 0, 0.05]])
    assert (b.name, b.fapu) == ("FAP 3 open_jaw", "MNS")
    assert b.indices.tolist() == [2, 2]
    np.testing.assert_array_equal(b.displacements, [[0.5, 0, 0], [0.25, 0.1, -2]])
    # a vertex listed twice gets the sum
    np.testing.assert_allclose(b.dense(4), [[0, 0, 0], [0, 0, 0], [0.75, 0.1, -2], [0, 0, 0]])
    # a unit without a name comment gets a descriptive default
    assert (c.name, c.fapu) == ("animation unit 2", None)
    assert c.indices.tolist() == [1]

    (s,) = w.shape_units
    assert (s.name, s.fapu) == ("Face width", None)
    assert s.indices.tolist() == [1, 2]
    np.testing.assert_array_equal(s.displacements, [[0.2, 0, 0], [-0.2, 0, 0]])

    assert w.animation_parameters == {0: 0.25, 2: -0.5}
    assert w.shape_parameters == {0: 1.5}
    assert w.texture_coords == {0: (0.0, 1.0), 1: (1.0, 1.0), 3: (0.5, 0.5)}
    assert w.texture_file == "textures/face.ppm"
    np.testing.assert_array_equal(w.global_rotation, [0.1, 0.2, 0.3])
    np.testing.assert_array_equal(w.global_scale, [1, 2, 3])
    np.testing.assert_array_equal(w.global_translation, [4, 5, 6])


def test_small_file_line_ends_and_defaults():
    w = parse_wfm(SMALL)
    assert w.source == "<string>"
    same_wireframe(parse_wfm(SMALL.replace("\n", "\r\n")), w)
    same_wireframe(parse_wfm(SMALL.replace("\n", "\r")), w)
    same_wireframe(parse_wfm(SMALL.rstrip("\n")), w)  # no final line end
    minimal = parse_wfm("1\n0 0 0\n0\n0\n0\n0\n0\n0\n0 0 0\n1 1 1\n0 0 0")
    assert minimal.faces.shape == (0, 3) and minimal.animation_units == ()
    assert minimal.texture_file is None and minimal.texture_coords == {}


def test_small_file_errors_point_at_the_line():
    lines = SMALL.split("\n")

    def at(content: str) -> int:
        (i,) = [i for i, ln in enumerate(lines) if ln == content]
        return i + 1

    def variant(lineno: int, new: str) -> str:
        out = list(lines)
        out[lineno - 1] = new
        return "\n".join(out)

    n = at("2 -0.5")  # an animation parameter
    expect_error(variant(n, "3 -0.5"), n, "unit index in 0..2")
    expect_error(variant(n, "2 nan"), n, "'index value' in the animation parameters", "finite")
    n = at("0 1.5")  # the shape parameter
    expect_error(variant(n, "1 1.5"), n, "unit index in 0..0")
    n = at("0 0.0 1.0")  # a texture coordinate
    expect_error(variant(n, "4 0.0 1.0"), n, "vertex index in 0..3")
    expect_error(variant(n, "0 0.0"), n, "'vertex u v' texture coordinate")
    n = at("3") if lines.count("3") == 1 else at("# TEXTURE:") + 1
    assert lines[n - 1] == "3" and lines[n - 2] == "# TEXTURE:"
    expect_error(variant(n, "5"), n, "texture coordinates count between 0 and 4")
    n = at("2") if lines.count("2") == 1 else at("# FACE LIST:") + 1
    expect_error(variant(n, "1"), n + 2, "the number of animation units", "'1 2 3'")
    # the texture file name is required when coordinates are given: the
    # global motion shifts up by one line and the translation is missing
    no_name = [ln for ln in lines if ln != "textures/face.ppm"]
    expect_error("\n".join(no_name), len(no_name) - 1, "global translation 'x y z'")


# --------------------------------------------------------------------------
# Malformed variants of the real text


def _line_of(label: str) -> int:
    (n,) = [n for n, lab in data_line_labels(candide_lines()) if lab == label]
    return n


def _replaced(lineno: int, new: str) -> str:
    lines = candide_lines()
    lines[lineno - 1] = new
    return join(lines)


@needs_candide
@pytest.mark.parametrize("start", [0, 1, 18])
def test_truncated_every_37th_line(start):
    lines = candide_lines()
    labels = data_line_labels(lines)
    last_data = labels[-1][0]
    for k in range(start, len(lines) + 1, 37):
        text = join(lines[:k])
        missing = [lab for n, lab in labels if n > k]
        if not missing:
            assert k >= last_data
            parse_wfm(text)
            continue
        err = expect_error(text, k, missing[0], "'end of file'")
        assert err.found == "end of file"


@needs_candide
def test_truncated_right_before_the_last_line():
    lines = candide_lines()
    last_data = data_line_labels(lines)[-1][0]
    expect_error(join(lines[: last_data - 1]), last_data - 1, "global translation")
    parse_wfm(join(lines[:last_data]))


@needs_candide
def test_vertex_count_too_large():
    n = _line_of("number of vertices")
    faces_count = _line_of("number of faces")
    # one vertex too many: the face count line is read as vertex 113
    expect_error(_replaced(n, "114"), faces_count, "'x y z' of vertex 113", "'184'")
    expect_error(_replaced(n, "99999999"), n, "vertices count between 0 and 1000000")
    # one too few: vertex 112 is read as the face count
    expect_error(_replaced(n, "112"), _line_of("of vertex 112"), "the number of faces")


@needs_candide
def test_face_index_out_of_range():
    n = _line_of("of face 7")
    tok = data_lines(candide_lines())[2 + 113 + 7][1]
    expect_error(_replaced(n, f"{tok[0]} 113 {tok[2]}"), n, "vertex index in 0..112", "113")
    expect_error(_replaced(n, f"{tok[0]} {tok[1]} -1"), n, "vertex index in 0..112")
    expect_error(_replaced(n, f"{tok[0]} {tok[1]} 1.5"), n, "'v0 v1 v2' of face 7")


@needs_candide
@pytest.mark.parametrize("bad", ["abc", "1,5", "0x10", "--1", "1e", "1.0.0"])
def test_non_number_in_a_vertex(bad):
    n = _line_of("of vertex 9")
    expect_error(_replaced(n, f"0.1 {bad} 0.2"), n, "'x y z' of vertex 9", bad)


@needs_candide
@pytest.mark.parametrize("bad", ["nan", "NaN", "inf", "-inf", "Infinity", "1e999"])
def test_non_finite_vertex_coordinate(bad):
    n = _line_of("of vertex 30")
    expect_error(_replaced(n, f"0.1 0.2 {bad}"), n, "'x y z' of vertex 30", "finite")


@needs_candide
def test_non_finite_unit_displacement():
    lines = candide_lines()
    tags, entries = unit_block(lines, "Jaw drop")
    count_line = _line_of("vertices of animation unit 5")
    first = count_line + 1
    v = entries[0][0]
    expect_error(_replaced(first, f"{v} 0 nan 0"), first, "for animation unit 5 (Jaw drop)", "finite")


@needs_candide
@pytest.mark.parametrize(
    "label, new, expected",
    [
        ("of vertex 3", "0.1 0.2", "'x y z' of vertex 3"),
        ("of vertex 3", "0.1 0.2 0.3 0.4", "'x y z' of vertex 3"),
        ("of face 0", "1 2", "'v0 v1 v2' of face 0"),
        ("of face 0", "1 2 3 4", "'v0 v1 v2' of face 0"),
        ("number of faces", "184 3", "the number of faces"),
        ("number of animation units", "", "the number of animation units"),
        ("global scale", "1 1", "global scale 'x y z'"),
    ],
)
def test_wrong_number_of_tokens(label, new, expected):
    n = _line_of(label)
    if new == "":
        lines = candide_lines()
        lines[n - 1] = "70 70"
        text = join(lines)
    else:
        text = _replaced(n, new)
    expect_error(text, n, expected)


@needs_candide
def test_wrong_number_of_tokens_in_a_unit():
    n = _line_of("vertices of shape unit 2") + 1
    expect_error(_replaced(n, "3 0.1 0.2"), n, "'vertex dx dy dz' for shape unit 2")


@needs_candide
def test_au_vertex_index_out_of_range():
    lines = candide_lines()
    _, entries = unit_block(lines, "Jaw drop")
    count_line = _line_of("vertices of animation unit 5")
    assert int(lines[count_line - 1]) == len(entries)
    first = count_line + 1
    expect_error(_replaced(first, "113 0 0.1 0"), first, "vertex index in 0..112", "113")
    expect_error(_replaced(first, "-1 0 0.1 0"), first, "vertex index in 0..112")
    expect_error(_replaced(first, "1.0 0 0.1 0"), first, "'vertex dx dy dz' for animation unit 5")
    su = _line_of("vertices of shape unit 0") + 1
    expect_error(_replaced(su, "500 0 0.1 0"), su, "vertex index in 0..112")


@needs_candide
@pytest.mark.parametrize(
    "label, what",
    [
        ("number of vertices", "vertices"),
        ("number of faces", "faces"),
        ("number of animation units", "animation units"),
        ("number of shape units", "shape units"),
        ("vertices of animation unit 5", "vertices of animation unit 5"),
        ("number of animation parameters", "animation parameters"),
        ("number of shape parameters", "shape parameters"),
        ("number of texture coordinates", "texture coordinates"),
    ],
)
def test_negative_counts(label, what):
    n = _line_of(label)
    expect_error(_replaced(n, "-1"), n, f"{what} count between 0 and", "'-1'")


@needs_candide
def test_non_integer_count():
    n = _line_of("number of faces")
    expect_error(_replaced(n, "184.0"), n, "the number of faces (one non-negative integer)")


@needs_candide
@pytest.mark.parametrize("garbage", ["1 2 3", "x", "0", "end"])
def test_trailing_garbage_after_global_motion(garbage):
    lines = candide_lines()
    text = join(lines + [garbage])
    expect_error(text, len(lines) + 1, "end of file after the global motion", garbage)
    # comments and blank lines after it are fine
    parse_wfm(join(lines + ["", "# more comments", "   "]))


@needs_candide
def test_binary_bytes(tmp_path):
    raw = candide_bytes()
    p = tmp_path / "binary.wfm"
    p.write_bytes(raw[:500] + b"\x00\x01\x02\xff" + raw[500:])
    with pytest.raises(WfmFormatError, match="binary") as info:
        read_wfm(p)
    assert str(p) in str(info.value) and "a text file" in str(info.value)
    # control bytes without NUL inside a data line: an error at that line
    n = _line_of("of vertex 2")
    lines = candide_lines()
    lines[n - 1] = lines[n - 1].replace(" ", "\x01", 1)
    expect_error(join(lines), n, "'x y z' of vertex 2")


def test_binary_file_without_a_model(tmp_path):
    p = tmp_path / "noise.wfm"
    p.write_bytes(bytes(range(256)) * 4)
    with pytest.raises(WfmFormatError):
        read_wfm(p)
    p.write_bytes(bytes(range(1, 256)) * 4)  # no NUL: decoded, still no model
    with pytest.raises(WfmFormatError, match=r"noise\.wfm:1: expected the number of vertices"):
        read_wfm(p)


def test_empty_file(tmp_path):
    for text in ("", "\n\n", "# only a comment\n", "   \n\t\n"):
        err = expect_error(text, text.count("\n"), "the number of vertices", "'end of file'")
        assert err.found == "end of file"
    p = tmp_path / "empty.wfm"
    p.write_bytes(b"")
    with pytest.raises(WfmFormatError, match=r"empty\.wfm: expected the number of vertices"):
        read_wfm(p)


def test_missing_file(tmp_path):
    p = tmp_path / "nope" / "candide3.wfm"
    with pytest.raises(WfmFormatError) as info:
        read_wfm(p)
    assert info.value.line == 0
    assert str(p) in str(info.value) and "a readable file" in str(info.value)
    with pytest.raises(WfmFormatError, match="a readable file"):
        read_wfm(tmp_path)  # a directory


# --------------------------------------------------------------------------
# Fuzzing: nothing but WfmFormatError may escape


def _parse_or_format_error(text: str):
    try:
        w = parse_wfm(text)
    except WfmFormatError as err:
        assert err.line >= 0 and isinstance(str(err), str)
        return None
    assert isinstance(w, Wireframe)
    assert w.vertices.shape == (w.n_vertices, 3) and np.isfinite(w.vertices).all()
    if len(w.faces):
        assert 0 <= w.faces.min() and w.faces.max() < w.n_vertices
    for u in w.animation_units + w.shape_units:
        if len(u.indices):
            assert 0 <= u.indices.min() and u.indices.max() < w.n_vertices
        assert np.isfinite(u.displacements).all()
    return w


_TOKENS = st.one_of(
    st.text(max_size=8),
    st.sampled_from(
        ["-1", "0", "113", "184", "1e999", "nan", "-inf", "0x1", "1_0", "１２", "٣",
         "9" * 5000, "1e-400", "+3", "3.", ".5", "#", "# MNS", "\x00", "\ufeff"]
    ),
)


@st.composite
def mutated_real_text(draw) -> str:
    lines = candide_lines()
    for _ in range(draw(st.integers(1, 4))):
        i = draw(st.integers(0, len(lines) - 1))
        op = draw(st.sampled_from(["delete", "duplicate", "move", "replace_line",
                                   "random_line", "token", "insert", "swap"]))
        if op == "delete":
            del lines[i]
        elif op == "duplicate":
            lines.insert(i, lines[i])
        elif op == "move":
            lines.insert(draw(st.integers(0, len(lines))), lines.pop(i))
        elif op == "replace_line":
            lines[i] = lines[draw(st.integers(0, len(lines) - 1))]
        elif op == "random_line":
            lines[i] = draw(st.text(max_size=30))
        elif op == "token":
            tok = lines[i].split()
            if tok:
                tok[draw(st.integers(0, len(tok) - 1))] = draw(_TOKENS)
                lines[i] = " ".join(tok)
        elif op == "insert":
            at = draw(st.integers(0, len(lines[i])))
            lines[i] = lines[i][:at] + draw(st.text(min_size=1, max_size=5)) + lines[i][at:]
        else:
            j = draw(st.integers(0, len(lines) - 1))
            lines[i], lines[j] = lines[j], lines[i]
        if not lines:
            break
    return "\n".join(lines)


@needs_candide
@FUZZ
@given(mutated_real_text())
def test_fuzz_mutated_real_text(text):
    _parse_or_format_error(text)


@needs_candide
@settings(max_examples=100, deadline=None)
@given(st.data())
def test_fuzz_bad_token_errors_at_its_line(data):
    """Any data token replaced by a non-number fails exactly at its line."""
    lines = candide_lines()
    rows = data_lines(lines)
    lineno, tok = rows[data.draw(st.integers(0, len(rows) - 1))]
    tok[data.draw(st.integers(0, len(tok) - 1))] = data.draw(st.sampled_from(["@", "x1", "1..2", "nanx"]))
    lines[lineno - 1] = " ".join(tok)
    with pytest.raises(WfmFormatError) as info:
        parse_wfm(join(lines))
    assert info.value.line == lineno


@needs_candide
@settings(max_examples=100, deadline=None)
@given(st.data())
def test_fuzz_deleted_data_line_is_an_error(data):
    """Dropping any data line breaks the file, never earlier than that line."""
    lines = candide_lines()
    rows = data_lines(lines)
    lineno, _ = rows[data.draw(st.integers(0, len(rows) - 1))]
    del lines[lineno - 1]
    with pytest.raises(WfmFormatError) as info:
        parse_wfm(join(lines))
    assert info.value.line >= lineno - 1


@needs_candide
@FUZZ
@given(st.integers(0, 10**6), st.booleans())
def test_fuzz_truncated_at_byte_offsets(offset, utf8):
    raw = candide_bytes()
    if utf8:
        raw = raw.decode("latin-1").encode("utf-8")  # a cut may split the ö
    cut = raw[: offset % (len(raw) + 1)]
    _parse_or_format_error(decode_wfm_bytes(cut))


@FUZZ
@given(st.text())
def test_fuzz_arbitrary_text(text):
    _parse_or_format_error(text)


@FUZZ
@given(st.lists(st.one_of(_TOKENS, st.sampled_from(["0", "1", "0 0 0", "1 1 1", "0 0 0 0"])), max_size=30))
def test_fuzz_structured_small_text(tokens):
    # a valid three-vertex start followed by random lines reaches deep sections
    _parse_or_format_error("3\n0 0 0\n1 0 0\n0 1 0\n1\n0 1 2\n" + "\n".join(tokens))


@FUZZ
@given(st.binary(max_size=200))
def test_fuzz_arbitrary_bytes(data):
    _parse_or_format_error(decode_wfm_bytes(data))
