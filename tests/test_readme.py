"""The README stays a README and stays true: short, its API tour runs, its Quick start
matches .ci/run, and what it no longer says has its page in the documentation."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def test_readme_is_at_most_200_lines():
    assert len(README.splitlines()) <= 200


def test_api_tour_runs_and_converges():
    code = re.search(r"```python\n(.*?)```", README, re.S).group(1)
    assert len(code.splitlines()) <= 35  # a tour, not a manual
    namespace: dict = {}
    exec(compile(code, "README.md", "exec"), namespace)
    assert namespace["report"].min_rank == 4
    assert not namespace["resp"].diverged
    assert abs(namespace["resp"].outputs["r"][-1] - 0.3) < 5e-3
    # the experiments layer gives the same closed loop's summary as the command
    assert namespace["run"].converged is True
    assert namespace["run"].summary["max_abs_tau"] > 0.3  # at least tau* = m g r*


def test_quick_start_commands_are_the_ci_command_and_reproduce():
    ci = (ROOT / ".ci" / "run").read_text()
    command = next(line.strip() for line in ci.splitlines() if "pytest" in line)
    quick_start = README.split("## Quick start", 1)[1].split("##", 1)[0]
    block = re.search(r"```bash\n(.*?)```", quick_start, re.S).group(1).splitlines()
    assert block == ["python -m pip install . && bbtool reproduce --out figures", command]


def test_one_line_per_subcommand():
    from bbtool.cli.main import SUBCOMMANDS, command_name

    rows = re.findall(r"^\| `bbtool (\w+)` \|", README, re.M)
    assert rows == [command_name(add) for add in SUBCOMMANDS]


#: The sections the README had before it was cut to a README, and the page each now has
#: (a heading of that page must carry these words).
MOVED = {
    "Command line": ("docs/cli.md", "Command line"),
    "Outputs, errors and limits": ("docs/cli.md", "Outputs, errors and limits"),
    "The experiments layer": ("docs/guides/experiments.md", "The experiments layer"),
    "The notebook": ("docs/guides/experiments.md", "The notebook"),
    "Verdicts": ("docs/guides/verdicts_atlas.md", "Verdicts: rank losses, gain bound"),
    "Figures": ("docs/guides/closed_loops.md", "Figures"),
    "Divergence and convergence": ("docs/guides/closed_loops.md", "Divergence and convergence"),
    "Initial states": ("docs/guides/closed_loops.md", "Initial states relative to the nominal"),
    "Whole-horizon summaries": ("docs/guides/closed_loops.md", "Whole-horizon summaries"),
    "References": ("docs/guides/planning_references.md", "References: tracking, waypoints"),
    "The real rig": ("docs/guides/rig_montecarlo.md", "The real rig"),
    "Sweeps on a cluster": ("docs/guides/sweeps_cluster.md", "Sweeps on a cluster"),
    "Optimal designs": ("docs/guides/designs_compare.md", "Optimal designs"),
    "Architecture": ("docs/architecture.md", "Architecture"),
    "The batch integrator": ("docs/architecture.md", "The batch integrator"),
    "The fused path": ("docs/architecture.md", "The fused path"),
    "Performance": ("benchmarks/README.md", "Benchmarks"),
    "Installation": ("docs/install.md", "Installation"),
}


def test_every_removed_section_has_its_page():
    for section, (page, heading) in MOVED.items():
        text = (ROOT / page).read_text(encoding="utf-8")
        headings = re.findall(r"^#+ (.*)$", text, re.M)
        assert any(h.startswith(heading) for h in headings), (section, page, headings)
        assert f"]({page})" in README, f"README.md does not link {page}"
