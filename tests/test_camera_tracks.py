"""Imported track files (core.tracks): the documented CSV and JSON formats, round trips, and
ParseError naming the line (and column) of the first problem."""

import numpy as np
import pytest

from contour_mocap.core.errors import ParseError
from contour_mocap.core.tracks import Track, read_tracks, write_tracks_csv, write_tracks_json


def sample_tracks():
    rng = np.random.default_rng(0)
    return [Track("Track.001", np.arange(1, 6), rng.uniform(0, 640, (5, 2))),
            Track('odd, "name"', np.array([3, 4, 9]), rng.uniform(0, 360, (3, 2)))]


@pytest.mark.parametrize("writer,suffix", [(write_tracks_csv, ".csv"), (write_tracks_json, ".json")])
def test_round_trip_keeps_names_frames_and_exact_pixels(tmp_path, writer, suffix):
    path = tmp_path / f"t{suffix}"
    writer(path, sample_tracks())
    back = read_tracks(path)
    assert [t.name for t in back] == [t.name for t in sample_tracks()]
    for got, want in zip(back, sample_tracks()):
        np.testing.assert_array_equal(got.frames, want.frames)
        np.testing.assert_array_equal(got.pixels, want.pixels)


def test_csv_allows_comments_blank_lines_any_row_order(tmp_path):
    path = tmp_path / "t.csv"
    path.write_text("# exported by hand\n\nTrack,Frame,X,Y\nb,2,1.5,2.5\na,7,3,4\nb,1,0.5,0.25\n")
    a, b = sorted(read_tracks(path), key=lambda t: t.name)
    assert (a.name, list(a.frames), a.pixels.tolist()) == ("a", [7], [[3.0, 4.0]])
    assert (list(b.frames), b.pixels.tolist()) == ([1, 2], [[0.5, 0.25], [1.5, 2.5]])


@pytest.mark.parametrize("text,line,expected", [
    ("name,frame,x,y\na,1,2,3\n", 1, "header"),
    ("track,frame,x,y\na,1,2,3\na,1.5,2,3\n", 3, "integer frame"),
    ("track,frame,x,y\na,1,2,3\n\na,2,nan,3\n", 4, "finite number"),
    ("track,frame,x,y\na,1,2\n", 2, "4 fields"),
    ("track,frame,x,y\na,1,2,3\nb,1,2,3\na,1,5,5\n", 4, "one marker per frame"),
    ("track,frame,x,y\n,1,2,3\n", 2, "track name"),
    ("# only a comment\n", 1, "header"),
])
def test_csv_errors_name_the_line(tmp_path, text, line, expected):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(ParseError, match=expected) as info:
        read_tracks(path)
    assert info.value.line == line and info.value.path == str(path)


GOOD_JSON = """{
  "format": "contour_mocap.tracks",
  "tracks": [
    {"name": "a", "markers": [
      [1, 10.5, 20.0],
      [2, 11.0, 21.0]
    ]}
  ]
}
"""


@pytest.mark.parametrize("old,new,line,column,expected", [
    ('[2, 11.0, 21.0]', '[2, 11.0]', 6, 7, r"\[frame, x, y\]"),
    ('[2, 11.0, 21.0]', '[2.5, 11.0, 21.0]', 6, 8, "integer frame"),
    ('[2, 11.0, 21.0]', '[2, "11", 21.0]', 6, 11, "finite number"),
    ('"contour_mocap.tracks"', '"other"', 2, 13, "format"),
    ('{"name": "a", ', '{', 4, 5, "name"),
    ('[2, 11.0, 21.0]\n', '[2, 11.0, 21.0],\n', 7, 5, "JSON value"),
    ('"tracks": [', '"tracks": {', 4, 5, "quoted member name"),
])
def test_json_errors_name_line_and_column(tmp_path, old, new, line, column, expected):
    path = tmp_path / "bad.json"
    assert old in GOOD_JSON
    path.write_text(GOOD_JSON.replace(old, new, 1))
    with pytest.raises(ParseError, match=expected) as info:
        read_tracks(path)
    assert (info.value.line, info.value.column) == (line, column)


def test_json_good_file_and_duplicate_frame(tmp_path):
    path = tmp_path / "t.json"
    path.write_text(GOOD_JSON)
    (track,) = read_tracks(path)
    assert track.frames.tolist() == [1, 2] and track.pixels.tolist() == [[10.5, 20.0], [11.0, 21.0]]
    path.write_text(GOOD_JSON.replace("[2, 11.0", "[1, 11.0"))
    with pytest.raises(ParseError, match="one marker per frame") as info:
        read_tracks(path)
    assert info.value.line == 6


def test_unreadable_file_is_a_parse_error(tmp_path):
    path = tmp_path / "t.csv"
    path.write_bytes(b"\xff\xfe\x00bad")
    with pytest.raises(ParseError, match="UTF-8"):
        read_tracks(path)
