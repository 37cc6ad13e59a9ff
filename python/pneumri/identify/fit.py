"""One entry point per record source: files (CSV, MCAP) or DataFrames."""

from __future__ import annotations

#: what `fit_frames` identifies
COMPONENTS = ("valve", "line", "valve+line", "friction", "mass")


def fit_files(files: list[str], component: str, *, rig=None, max_delay_s: float | None = None, valve: tuple[float, float] | None = None):
    """The `Fit` of `component` to the records in `files` (CSV or MCAP)."""
    from pneumri.identify.data import read_table

    return fit_frames([(str(path), read_table(path)) for path in files], component, rig=rig, max_delay_s=max_delay_s, valve=valve)


def fit_frames(frames, component: str, *, rig=None, max_delay_s: float | None = None, valve: tuple[float, float] | None = None):
    """The `Fit` of `component` to named DataFrames [(name, df)] with the columns
    of trace.csv / `pneumri.read_log` / docs/identify.md -- from files, from
    `Trace.to_pandas()`, or from the experiments of a run.  `rig` (friction,
    mass) gives areas, encoder count, stroke and the pressure model."""
    from pneumri.errors import InputError
    from pneumri.identify import friction, pressure
    from pneumri.identify.data import motion_record, pressure_record
    from pneumri.identify.report import combine

    if component not in COMPONENTS:
        raise InputError(f"component: got {component!r}; allowed: {', '.join(COMPONENTS)}")
    if component in ("valve", "line", "valve+line"):
        fits = []
        for path, df in frames:
            t, u, y, ucol, ycol = pressure_record(df, path, component)
            names = dict(input_name=f"{path}: {ucol}", output_name=f"{path}: {ycol}")
            if component == "valve":
                fits.append(pressure.fit_valve(t, u, y, **names))
            elif component == "line":
                # the valve outlet pressure is measured (sampled), not held as a command is
                fits.append(pressure.fit_line(t, u, y, max_delay_s=max_delay_s, input_held=not ucol.startswith("valve1_pressure"), **names))
            else:
                fits.append(pressure.fit_valve_line(t, u, y, max_delay_s=max_delay_s, valve=valve, **names))
        return combine(fits)
    if rig is None:
        from pneumri.rig import load_rig

        rig = load_rig("desai2011")
    runs, sources = [], []
    for path, df in frames:
        t, x, force, source = motion_record(df, path, rig)
        runs.append(friction.MotionRun(t, x, force, name=str(path)))
        sources.append(source)
    fit = friction.fit_friction(runs, count_m=rig["encoder.count_m"], stroke_m=rig["cylinder.stroke_m"], need=component)
    fit.notes.extend(f"force from {s}" for s in dict.fromkeys(sources))
    return fit
