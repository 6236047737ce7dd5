"""A training that starts after a MuJoCo render must not crash: triton's LLVM (CUDA builds of torch)
is loaded by ``pixelpilot.core.gl`` before Mesa's llvmpipe opens a context (see its docstring). Run
in a fresh interpreter, as the crash is a segmentation fault at library load."""

import subprocess
import sys

import pytest

SCRIPT = """
import pixelpilot.core.gl as gl
import mujoco, torch
xml = ('<mujoco><worldbody><light pos="0 0 3"/><geom type="box" size="1 1 1"/>'
       '<camera name="c" pos="0 -5 2" xyaxes="1 0 0 0 0.3 1"/></worldbody></mujoco>')
m = mujoco.MjModel.from_xml_string(xml); d = mujoco.MjData(m); mujoco.mj_forward(m, d)
r = mujoco.Renderer(m, 32, 32); r.update_scene(d, "c"); img = r.render()
assert img.mean() > 0
opt = torch.optim.Adam(torch.nn.Linear(4, 4).parameters())   # loads torch._dynamo (and triton, if installed)
r.update_scene(d, "c"); r.render()
print("preloaded" if gl.TRITON_PRELOADED else "no triton")
"""


def test_an_optimizer_after_a_render_does_not_crash():
    pytest.importorskip("mujoco")
    out = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() in ("preloaded", "no triton")
