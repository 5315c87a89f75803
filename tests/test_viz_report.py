"""report.html: the Markdown report as a page that loads alone, plus the tuning figure."""

from __future__ import annotations

import re
import shutil

import numpy as np
import pytest
from browser import Browser

from taskspace_fsmc.paper.report import write_report
from taskspace_fsmc.paper.reproduce import write_step_animations
from taskspace_fsmc.paper.scenario import PaperScenario, run_paper_steps
from taskspace_fsmc.viz.figures import save, trajectory_figure
from taskspace_fsmc.viz.html_report import markdown_to_html, write_html_report

FIGURE_KEYS = [
    "fig3_trajectory_smc", "fig4_errors_smc", "fig5_torques_smc", "fig6_errors_fsmc",
    "fig7_torques_fsmc", "fig9_disturbance_ofsmc", "fig10_errors_ofsmc",
    "fig11_torques_ofsmc", "extra_trajectory_fsmc", "extra_sliding_smc",
    "extra_sliding_fsmc", "extra_torque_zoom", "extra_stability", "extra_error_norm",
    "extra_phase_smc", "extra_phase_fsmc", "extra_spectrum_smc", "extra_spectrum_fsmc",
    "step3_torque_overlay",
]


@pytest.fixture(scope="module")
def report_dir(tmp_path_factory):
    """A short reproduction: real steps, report.md and animations; one PNG for each figure."""
    out = tmp_path_factory.mktemp("report")
    scenario = PaperScenario(duration_s=1.2)
    outcomes, _ = run_paper_steps(scenario, log=lambda *_: None)
    summary = {"paper": "A novel self-adaptive modified bat fuzzy sliding mode control",
               "scenario": scenario.describe(),
               "steps": {k: {"title": o.title, "controller": o.result.controller,
                             "gains": o.result.gains, **o.metrics.to_dict()}
                         for k, o in outcomes.items()}}
    save(trajectory_figure(outcomes["smc"].result, "trajectory"), out / "one.png")
    figures = {}
    for key in FIGURE_KEYS:  # the figures' content is tested elsewhere; their links here
        shutil.copy(out / "one.png", out / f"{key}.png")
        figures[key] = f"{key}.png"
    rng = np.random.default_rng(1)
    from taskspace_fsmc.tuning import IterationRecord
    from taskspace_fsmc.viz.tuning_figures import convergence_figure

    costs = np.minimum.accumulate(rng.uniform(1e-4, 1e-2, 40))
    save(convergence_figure({"SAMBA": [IterationRecord(i, i + 1, c, 0.5, 0.5, 0.0)
                                       for i, c in enumerate(costs)]}),
         out / "tuning_convergence.png")
    figures["tuning_convergence"] = "tuning_convergence.png"
    write_report(out / "report.md", summary, figures, outcomes)
    animations = write_step_animations(outcomes, out)
    from taskspace_fsmc.paper.figures import PAPER_CAPTIONS

    write_html_report(out, summary, figures, animations, captions={
        "tuning_convergence": PAPER_CAPTIONS["step3_tuning_convergence"]})
    return out, summary, figures, animations


@pytest.fixture(scope="module")
def browser():
    b = Browser()
    yield b
    b.close()


def test_report_html_has_the_claims_figures_and_animations(report_dir):
    out, summary, figures, animations = report_dir
    page = (out / "report.html").read_text()
    assert "<h1>Reproduction of the paper" in page
    assert "Paper: the torques chatter" in page  # the paper's claim, from report.md
    assert page.count("<table>") == 4  # the claims summary, then one per step
    for name in figures.values():
        assert f'src="{name}"' in page
    for name in animations.values():
        assert f'href="{name}"' in page and f'<iframe src="{name}"' in page
    assert "http://" not in page and "https://" not in page
    assert page.index("<h2>Animations</h2>") < page.index("<h2>Step 1")


def test_report_html_loads_alone_in_a_browser(browser, report_dir):
    out, _, figures, animations = report_dir
    page, log = browser.open(out / "report.html", settle_ms=300)
    page.evaluate("() => { for (const f of document.querySelectorAll('iframe, img')) "
                  "f.loading = 'eager'; }")
    page.evaluate("() => window.scrollTo(0, document.body.scrollHeight)")
    page.wait_for_function("() => Array.from(document.images).every(i => i.complete)")
    page.wait_for_timeout(1500)
    widths = page.evaluate("() => Array.from(document.images).map(i => i.naturalWidth)")
    frames = [f.evaluate("() => typeof TASKSPACE_FSMC_ANIMATION === 'object' && "
                         "viewer.animator.actions.length > 0")
              for f in page.frames if f != page.main_frame]
    page.close()
    assert log.errors == []
    assert log.outside_requests == []
    assert all(r.startswith("file://") for r in log.requests)
    assert len(widths) == len(figures) and min(widths) > 0  # every figure loaded
    assert frames == [True] * len(animations)  # every embedded animation ran


def test_markdown_converter_covers_the_report_subset():
    text = ("# T\n\nA *b* **c** `d<e>` [l](x.html)\ncontinued.\n\n- one\n  more\n- two\n\n"
            "| a | b |\n|---|---|\n| 1 | 2 |\n\n![alt](f.png)\n![alt2](g.png)\n")
    got = markdown_to_html(text)
    assert "<h1>T</h1>" in got
    assert ("<p>A <em>b</em> <strong>c</strong> <code>d&lt;e&gt;</code> "
            '<a href="x.html">l</a> continued.</p>') in got
    assert "<ul><li>one more</li><li>two</li></ul>" in got
    assert "<thead><tr><th>a</th><th>b</th></tr></thead><tbody><tr><td>1</td><td>2</td>" in got
    assert got.count("<figure>") == 2


def test_tuning_convergence_figure_shows_costs_and_probabilities():
    from taskspace_fsmc.tuning import IterationRecord
    from taskspace_fsmc.viz.tuning_figures import convergence_figure

    records = [IterationRecord(i, 10 * (i + 1), c, 0.5 + 0.1 * i, 0.5 - 0.1 * i, float(i))
               for i, c in enumerate([3.0, 2.0, 2.0, 1.0])]
    fig = convergence_figure({"run": records})
    cost_line = fig.axes[0].get_lines()[0]
    np.testing.assert_array_equal(cost_line.get_ydata(), [3, 2, 2, 1])
    np.testing.assert_array_equal(cost_line.get_xdata(), [10, 20, 30, 40])
    assert fig.axes[1].get_xlabel() == "evaluations (rollouts)"
    assert len(fig.axes[1].get_lines()) == 2


def test_report_opens_with_the_claims_table_and_captions(report_dir):
    out, summary, figures, _ = report_dir
    page = (out / "report.html").read_text()
    top = page.index("<h2>Summary: the paper's claims and ours</h2>")
    assert top < page.index("<h2>Scenario")
    table = page[top:page.index("</table>", top)]
    assert "<th>paper claim</th><th>ours</th><th>verdict</th>" in table
    assert table.count("<tr>") >= 7  # the header and six claims
    assert 'class="verdict-reproduced"' in table
    # every figure has a caption that is a sentence, not its file or figure number
    captions = re.findall(r"<figcaption>(.*?)</figcaption>", page, flags=re.S)
    assert len(captions) == len(figures)
    assert all(len(c) > 50 for c in captions), [c for c in captions if len(c) <= 50]


def test_report_reads_on_a_phone_width_screen(browser, report_dir):
    out = report_dir[0]
    page = browser.context.new_page()
    page.set_viewport_size({"width": 390, "height": 844})
    page.goto((out / "report.html").resolve().as_uri(), wait_until="load")
    page.wait_for_timeout(500)
    got = page.evaluate("""() => ({
      page: document.documentElement.scrollWidth, view: window.innerWidth,
      images: Array.from(document.images).map(i => i.getBoundingClientRect().right),
      tables: Array.from(document.querySelectorAll('.table-wrap'))
          .map(t => t.getBoundingClientRect().right),
      font: parseFloat(getComputedStyle(document.body).fontSize)})""")
    page.close()
    assert got["page"] <= got["view"], "the page scrolls sideways on a phone"
    assert max(got["images"]) <= got["view"] + 0.5
    assert max(got["tables"]) <= got["view"] + 0.5  # wide tables scroll inside their box
    assert got["font"] >= 14


def test_step3_heading_says_whose_gains_it_shows_without_tuning(report_dir):
    out, *_ = report_dir
    report = (out / "report.md").read_text()
    assert ("## Step 3: FSMC with the paper's Table III gains under the challenging "
            "disturbance") in report
    assert "default-cost" not in report  # nothing was tuned: no tuning section either
    assert "![Step 3 torque overlay](step3_torque_overlay.png)" in report
