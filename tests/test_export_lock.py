"""An export folder belongs to one process: a second exporter (or a run) there is refused,
naming the holder, before it removes anything."""

import subprocess
import sys

import pytest

from rvm1.scenarios.exports.export import export_scenario
from rvm1.scenarios.spec import ScenarioError


def test_an_export_into_a_folder_another_process_holds_is_refused_naming_it(tmp_path):
    out = tmp_path / "export"
    out.mkdir()
    leftover = out / ".manifest.json.x.tmp"      # what a killed export would leave
    leftover.write_text("")
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys; from rvm1.scenarios.durable import lock_folder;"
         "lock_folder(sys.argv[1]); print('held', flush=True); sys.stdin.read()", str(out)],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"          # synchronised on the lock
        with pytest.raises(ScenarioError, match=rf"pid {holder.pid}"):
            export_scenario("scenarios/paper.toml", out)
        assert leftover.exists()                                   # nothing removed
    finally:
        holder.communicate("")
    assert holder.returncode == 0
