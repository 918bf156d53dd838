"""Rendering tests of the winglet study's report and figures (morphjax.studies.winglet_report / winglet_plots).

The results dictionary below follows notes/winglet_results_schema.md exactly, with n = 4 flight points and
deterministic, plausible numbers made up for the test: it checks the rendering (files, tables, computed
relative changes, schema errors), not the physics, which the study's own tests check on a --quick run.
"""

import csv
import math

import pytest

from morphjax.studies import winglet_plots, winglet_report

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _shape(span, fold, shear, winglet=True):
    """Beam, leading and trailing edges of a 6-node wing (+ winglet node), chord 2.57 -> 1.45 m, beam at 0.35 c."""
    ys = [span * i / 5 for i in range(6)]
    chords = [2.57 - (2.57 - 1.45) * i / 5 for i in range(6)]
    beam = [[0.0, y, 0.02 * y**2 / span] for y in ys]
    if winglet:
        f, s = math.radians(fold), math.radians(shear)
        tip = beam[-1]
        beam.append([tip[0] + 1.5 * math.sin(s), tip[1] + 1.5 * math.cos(s) * math.cos(f),
                     tip[2] + 1.5 * math.cos(s) * math.sin(f)])
        chords.append(0.725)
    return {"beam": beam, "leading_edge": [[x - 0.35 * c, y, z] for (x, y, z), c in zip(beam, chords)],
            "trailing_edge": [[x + 0.65 * c, y, z] for (x, y, z), c in zip(beam, chords)]}


def results_fixture():
    """A schema-complete results dict, n = 4 (one point per phase), numbers plausible for an ATR 42."""
    n = 4
    altitude, eas = [460.0, 5182.0, 2750.0, 1500.0], [82.3, 104.6, 112.6, 82.2]
    mass, distance = [16360.0, 16189.0, 15342.0, 15219.0], [0.0, 87e3, 755e3, 881e3]
    mission = []
    for k, phase in enumerate(["climb", "cruise", "descent", "hold"]):
        sigma = (1 - 2.25577e-5 * altitude[k]) ** 4.2559  # ISA density ratio
        sound = 340.29 * math.sqrt(1 - 2.25577e-5 * altitude[k])
        mission.append({"phase": phase, "altitude": altitude[k], "eas": eas[k], "tas": eas[k] / math.sqrt(sigma),
                        "mach": eas[k] / math.sqrt(sigma) / sound, "mass": mass[k], "weight": mass[k] * 9.80665,
                        "dive_eas": 154.3, "dive_tas": 154.3 / math.sqrt(sigma),
                        "dive_mach": 154.3 / math.sqrt(sigma) / sound, "distance": distance[k]})
    weights = [(distance[min(k + 1, n - 1)] - distance[max(k - 1, 0)]) / 2 for k in range(n)]
    d0 = [5200.0, 4800.0, 4500.0, 4100.0]
    saving = {"original": [0.0] * 4, "morphing": [0.05, 0.04, 0.03, 0.035],
              "fixed_flight": [0.02, 0.02, 0.01, 0.02], "fixed_cruise": [0.015, 0.022, 0.012, 0.018]}
    rbm0 = [1.20e6, 1.15e6, 1.10e6, 1.08e6]
    rbm_allow = 1.025 * max(rbm0)
    rbm = {"original": rbm0, "morphing": [0.999 * rbm_allow, 0.996 * rbm_allow, 0.95 * rbm_allow, 0.97 * rbm_allow],
           "fixed_flight": [0.998 * rbm_allow, 0.97 * rbm_allow, 0.93 * rbm_allow, 0.92 * rbm_allow],
           "fixed_cruise": [0.997 * rbm_allow, 0.975 * rbm_allow, 0.94 * rbm_allow, 0.93 * rbm_allow]}
    fixed = {"fixed_flight": [-55.0, 60.0, -12.0], "fixed_cruise": [-50.0, 60.0, -13.0]}
    angles = {"original": None, "morphing": [[-70.0, 60.0, -20.0], [-50.0, 55.0, -12.0], [-20.0, 30.0, -5.0],
                                             [-10.0, 20.0, -3.0]],
              **{c: [a] * n for c, a in fixed.items()}}
    cases = {}
    for c, s in saving.items():
        drag = [d * (1 - x) for d, x in zip(d0, s)]
        energy = sum(w * d for w, d in zip(weights, drag))
        cases[c] = {"angles": angles[c], "drag": drag, "rbm": rbm[c], "cl_min": [-0.05, 0.02, 0.01, 0.03],
                    "cl_max": [0.92, 0.71, 0.55, 0.80], "cl_min_dive": [0.1, 0.08, 0.09, 0.1],
                    "cl_max_dive": [0.98, 0.97, 0.95, 0.96], "induced_drag": [0.4 * d for d in drag],
                    "viscous_drag": [0.6 * d for d in drag], "alpha": [5.1, 3.2, 2.5, 4.8],
                    "kkt": {"original": None, "morphing": [1e-7, 2e-7, 5e-8, 3e-7]}.get(c, 1e-6), "energy": energy}
    for c in cases:
        cases[c]["relative_energy"] = cases[c]["energy"] / cases["original"]["energy"] - 1
    cases["morphing"]["starts"] = [
        {"straight": cases["morphing"]["drag"][k] * 1.001, "previous": None if k == 0 else cases["morphing"]["drag"][k],
         "fixed_flight": cases["morphing"]["drag"][k] * 1.0005, "chosen": "straight" if k == 0 else "previous"}
        for k in range(n)]

    def mechanism(work, scale=1.0):
        work = [scale * w for w in work]
        clipped = [max(w, 0.0) for w in work]
        energy = [c + 0.1 * abs(w) for c, w in zip(clipped, work)]
        return {"work": work, "clipped": clipped, "energy": energy, "total_work": sum(work),
                "total_clipped": sum(clipped), "total_energy": sum(energy)}

    shear_work = [500.0, -40.0, -150.0, -60.0, -250.0]
    actuation = {"fold": mechanism([900.0, -120.0, 60.0, -30.0, 300.0]), "shear": mechanism(shear_work),
                 "twist": mechanism([80.0, -10.0, 20.0, -5.0, 30.0]),
                 "shear_with_skin": {**mechanism(shear_work, 3000.0), "skin_stiffness": 3.26e6},
                 "shear_with_skin_paper": {**mechanism(shear_work, 4000.0), "skin_stiffness": 4.35e6}}
    shapes = {c: {str(k): _shape(12.3, *(angles[c][k][:2] if angles[c] else (0.0, 0.0)), winglet=c != "original")
                  for k in (0, 2)} for c in cases}
    return {"quick": True, "wing": {"span": 24.6, "area": 54.7, "aspect_ratio": 11.06, "root_chord": 2.57,
                                    "tip_chord": 1.45, "winglet_length": 1.5, "winglet_area": 1.631, "elements": 8},
            "mission": mission, "weights": weights, "rbm_allow": rbm_allow,
            "rbm_allow_per_point": [1.025 * r for r in rbm0], "cases": cases,
            "transitions": ["take-off -> 1", "1 -> 2", "2 -> 3", "3 -> 4", "4 -> landing"], "actuation": actuation,
            "loads": {"fold_moment": [-310.0, -280.0, -150.0, -120.0], "shear_moment": [42.0, 38.0, 20.0, 25.0],
                      "twist_moment": [-60.0, -55.0, -30.0, -28.0], "tip_force_lift": [820.0, 760.0, 400.0, 350.0],
                      "tip_force_chord": [-95.0, -88.0, -40.0, -52.0]},
            "shapes": shapes, "decisions": ["Morphing points solved one after another (a loop, no vmap)."],
            "discussion": ["Our fold is shallower than the paper's because **the test says so**.",
                           "A second paragraph with a [link](https://example.org) stays verbatim."],
            "timing": {"total_s": 93.4, "pieces": {"original wing": 20.5, "fixed_flight": 41.2},
                       "machine": "2-core test machine"}}


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    """Both writers run once into one folder."""
    directory = tmp_path_factory.mktemp("winglet")
    results = results_fixture()
    return results, directory, winglet_report.write_report(results, directory), \
        winglet_plots.write_figures(results, directory)


def test_files_exist_and_figures_are_png(written):
    results, directory, report, figures = written
    assert {p.name for p in report} == {"report.md", "mission.csv", "drag.csv", "angles.csv", "actuation.csv",
                                        "loads.csv"}
    assert len(figures) == 15 and {p.name for p in figures} == {f for f, _ in winglet_report.FIGURES.values()}
    for path in report + figures:
        assert path.parent in (directory, directory / "figures") and path.stat().st_size > 0
    for path in figures:
        assert path.read_bytes()[:8] == PNG_SIGNATURE, path
    assert not list(directory.rglob("*.tmp"))  # atomic writes leave no temporary file


def test_csv_rows(written):
    results, directory, _, _ = written
    n = len(results["mission"])
    for name, rows in [("mission", n), ("drag", n), ("angles", n), ("loads", n), ("actuation", n + 1)]:
        with open(directory / f"{name}.csv", newline="") as f:
            table = list(csv.reader(f))
        assert len(table) == rows + 1 and all(len(r) == len(table[0]) for r in table), name
    with open(directory / "drag.csv", newline="") as f:
        drag = list(csv.DictReader(f))
    d, d0 = results["cases"]["morphing"]["drag"][1], results["cases"]["original"]["drag"][1]
    assert float(drag[1]["morphing_relative_drag"]) == pytest.approx(d / d0 - 1, rel=1e-12)
    assert drag[0]["morphing_cl_max"] == repr(results["cases"]["morphing"]["cl_max"][0])


def test_report_content(written):
    results, directory, _, _ = written
    text = (directory / "report.md").read_text()
    energy = {c: results["cases"][c]["energy"] for c in results["cases"]}
    rows = [line for line in text.splitlines() if line.startswith("| ") and " N m" not in line]
    table5 = [r for r in rows if r.split("|")[1].strip().rstrip("¹") in winglet_report.LABELS.values()
              and "e" in r.split("|")[2]]
    assert len(table5) == 4
    for case, label in winglet_report.LABELS.items():
        row = next(r for r in table5 if r.split("|")[1].strip().rstrip("¹") == label)
        assert winglet_report.num(energy[case]) in row
        if case != "original":
            assert f"{100 * (energy[case] / energy['original'] - 1):+.1f} %" in row
    assert "does not add up" in text and "4.69e9" in text
    best = min(energy["fixed_flight"], energy["fixed_cruise"])  # the fixture's better fixed winglet: cruise
    ratio = (energy["morphing"] / energy["original"] - 1) / (best / energy["original"] - 1)
    assert f"saving is {winglet_report.num(ratio)} times" in text and "(Fixed winglet cruise)" in text
    assert f"saves {winglet_report.num(best - energy['morphing'])} N m more" in text
    for paragraph in results["discussion"]:
        assert f"\n{paragraph}\n" in text
    assert "- Morphing winglet: 1, 2 (" in text  # RBM active at >= 0.995 of the bound
    assert "Morphing points solved one after another" in text  # the study's own decision


def test_missing_key_is_named():
    results = results_fixture()
    del results["cases"]["morphing"]["starts"]
    with pytest.raises(KeyError, match=r"cases\.morphing\.starts"):
        winglet_report.check_results(results)
    results = results_fixture()
    del results["mission"][2]["dive_tas"]
    with pytest.raises(KeyError, match=r"mission\.2\.dive_tas"):
        winglet_report.write_report(results, "/nonexistent/never-written")
    results = results_fixture()
    results["actuation"]["twist"]["energy"].pop()
    with pytest.raises(ValueError, match=r"actuation\.twist\.energy.*5 entries"):
        winglet_plots.write_figures(results, "/nonexistent/never-written")
