//! The mock backend: copies commands to states, to test the pipeline without
//! a plant: the chamber pressures read back are the last valve commands, the
//! encoder stays at its start count, the force input reads a constant voltage.

use crate::hardware::{Commands, Hardware, Readings, Status};

pub struct MockHardware {
    count_m: f64,
    last: Commands,
    force_volts: f64,
    n_per_v: f64,
}

impl MockHardware {
    /// `count_m`: travel per count; the force input reads `force_volts`.
    pub fn new(count_m: f64, n_per_v: f64, force_volts: f64) -> Self {
        MockHardware { count_m, last: Commands::default(), force_volts, n_per_v }
    }
}

impl Hardware for MockHardware {
    fn name(&self) -> &'static str {
        "mock"
    }
    fn actuates(&self) -> bool {
        false // its encoder never moves, whatever the commands
    }
    fn configure(&mut self) -> Result<(), String> {
        let _ = (self.count_m, self.n_per_v);
        Ok(())
    }
    fn activate(&mut self) -> Result<(), String> {
        self.last = Commands::default();
        Ok(())
    }
    fn deactivate(&mut self) -> Result<(), String> {
        Ok(())
    }
    fn read(&mut self, _t: f64, _p: f64, out: &mut Readings) -> Status {
        out.counts = 0;
        out.force_volts = self.force_volts;
        out.p1_pa = self.last.valve_pa[0];
        out.p2_pa = self.last.valve_pa[1];
        Status::Ok
    }
    fn write(&mut self, _t: f64, _p: f64, cmd: &Commands) -> Status {
        self.last = *cmd;
        Status::Ok
    }
}
