"""``python -m policies.export``: lists every file it writes and refuses existing output files without --force."""

from __future__ import annotations

import pytest

from policies import export


def test_export_lists_every_file_and_refuses_to_overwrite(tmp_path, capsys):
    out = tmp_path / "exported"
    export.main(["--out", str(out)])
    listed = [line.removeprefix("wrote ") for line in capsys.readouterr().out.splitlines()]
    assert sorted(listed) == sorted(str(p) for p in out.iterdir())  # every file written, nothing else
    assert {"policy_jit.pt", "policy.onnx"} <= {p.name for p in out.iterdir()}
    stamp = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}

    with pytest.raises(SystemExit) as exc:
        export.main(["--out", str(out)])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "exists; pass --force to overwrite it" in err[0], err
    assert {p.name: p.stat().st_mtime_ns for p in out.iterdir()} == stamp  # nothing touched

    export.main(["--out", str(out), "--force"])
    again = [line.removeprefix("wrote ") for line in capsys.readouterr().out.splitlines()]
    assert sorted(again) == sorted(listed)
