"""`pneumri run --backend virtual --lockstep` against `simulate` (issue 10):
the same encoder counts at every tick, through the CLI and a real virtual-rig
process, for fig6 with SMC I and for the needle insertion with the phantom,
and on desai2011-stress (its seeded noise and breakaway draws, LuGre memory,
valve dead band and hysteresis give the same run in both)."""

import numpy as np
import pytest

import pneumri
from pneumri.rt.log import read_log

# frozen_time_s: the supervisor's frozen-encoder check (not under test) trips at
# the fig6 step at 42 s after a long hold; the measured force goes to the
# controller as in `simulate`
RIG = ["hardware.force.to_controller=true", "hardware.safety.frozen_time_s=100", "hardware.rt_priority=0", "hardware.lock_memory=false"]


@pytest.mark.parametrize("rig_name, profile, tissue", [("desai2011", "fig6", False), ("desai2011", "insertion", True), ("desai2011-stress", "fig6", False)])
def test_lockstep_run_has_the_encoder_counts_of_simulate(cli, tmp_path, rig_name, profile, tissue):
    log = tmp_path / "run.mcap"
    argv = ["run", "--backend", "virtual", "--lockstep", "--rig", rig_name, "--profile", profile, "--controller", "smc1", "--log", log, "--no-status"]
    for s in RIG:
        argv += ["--set", s]
    assert cli(*argv) == 0
    df = read_log(log).to_pandas()
    rig = pneumri.load_rig(rig_name, RIG)
    # the virtual rig's force sensor reports its raw (uncompensated) reading
    trace = pneumri.simulate(rig, "smc1", profile, tissue=tissue, compensate_hysteresis=False)
    sim_counts = np.floor(trace["position"] / rig["encoder.count_m"] + 0.5).astype(np.int64)
    assert len(df) == len(sim_counts)
    mismatch = np.flatnonzero(df["encoder_counts"].to_numpy() != sim_counts)
    assert mismatch.size == 0, f"first differing tick {mismatch[:1]}"
    assert np.ptp(sim_counts) > 1000  # the slider really moved
    if tissue:
        # the needle went through the phantom: the sensor read a resisting force
        assert np.nanmin(df["force_measured_n"].to_numpy()) < -0.5
