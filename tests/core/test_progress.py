"""omnisynth/core/progress.py: a bar on a terminal, a few plain lines elsewhere."""

import io

from tqdm import tqdm

from omnisynth.core.progress import PlainProgress, progress_bar, say


def test_a_file_gets_one_plain_line_per_tenth_and_no_control_codes():
    out = io.StringIO()
    bar = progress_bar(total=25, desc="rendering orifl190_calib", unit="frame", file=out)
    assert isinstance(bar, PlainProgress)
    for k in range(25):
        bar.set_postfix_str(f"frame {k}")
        bar.update(1)
    bar.close()
    text = out.getvalue()
    assert "\r" not in text and "\x1b" not in text
    lines = text.splitlines()
    assert len(lines) == 10  # 2.5, 5, ..., 25 frames: one line per tenth, the last at 25/25
    assert lines[0].startswith("rendering orifl190_calib: 3/25 frame (12 %), ")
    assert lines[-1].startswith("rendering orifl190_calib: 25/25 frame (100 %), ")
    assert lines[-1].endswith(", frame 24")


def test_few_items_each_get_a_line_and_close_adds_only_what_is_new():
    out = io.StringIO()
    with progress_bar(total=4, desc="calibrating", unit="calibrator", file=out) as bar:
        bar.update(1)
        bar.update(1)
    assert out.getvalue().count("\n") == 2  # closed at 2/4: nothing new to say
    out = io.StringIO()
    bar = progress_bar(desc="navigating", unit="step", file=out)  # no total
    for _ in range(120):
        bar.update(1)
    bar.close()
    counts = [line.split(": ")[1].split()[0] for line in out.getvalue().splitlines()]
    assert counts == ["1", "2", "5", "10", "20", "50", "100", "120"]


def test_a_terminal_gets_tqdm_and_say_writes_plain_lines_to_a_file():
    class Terminal(io.StringIO):
        def isatty(self):
            return True

    assert isinstance(progress_bar(total=3, desc="x", file=Terminal()), tqdm)
    out = io.StringIO()
    say("omnisynth: ok, xi = 2.9154", file=out)
    assert out.getvalue() == "omnisynth: ok, xi = 2.9154\n"


def test_a_callback_opens_its_bar_at_the_first_call_and_moves_it_to_done(monkeypatch):
    import omnisynth.core.progress as progress

    out = io.StringIO()
    monkeypatch.setattr(progress.sys, "stderr", out)
    with progress.ProgressCallback("rendering x", "frame") as callback:
        assert callback.bar is None and out.getvalue() == ""  # nothing before the work
        callback(0, 3, "started")
        callback(2, 3, "rendered")  # two frames at once: the bar moves to done
        callback(3, 3, "rendered")
    lines = out.getvalue().splitlines()
    assert lines == [line for line in lines if line.startswith("rendering x: ")]
    assert [line.split(": ")[1].split()[0] for line in lines] == ["2/3", "3/3"]
    assert lines[-1].endswith(", rendered")
