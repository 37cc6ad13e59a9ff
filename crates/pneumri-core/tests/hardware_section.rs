//! `[hardware]` is parsed and validated when the rig is loaded (issue 10 and
//! 9): a typo or a bad value is caught by `simulate` as by `run`, with the key
//! named — not at run time, and never as a panic.

use pneumri_core::Rig;

fn load_error(key: &str, value: &str) -> String {
    let o = [(key.to_string(), value.to_string())];
    match Rig::builtin("desai2011", &o).unwrap() {
        Ok(_) => panic!("{key} = {value} accepted"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn hardware_mistakes_are_caught_at_load_naming_the_key() {
    for (key, value, named) in [
        ("hardware.backend", "\"serial\"", "backend"),
        ("hardware.safety.soft_min_m", "0.151", "hardware.safety.soft_max_m"),
        ("hardware.safety.soft_max_m", "0.5", "hardware.safety.soft_max_m"),
        ("hardware.safety.frozen_tme_s", "1.0", "frozen_tme_s"),
        ("hardware.rt_priority", "500", "hardware.rt_priority"),
        ("hardware.virtual.connect_timeout_s", "nan", "hardware.virtual.connect_timeout_s"),
        ("hardware.virtual.connect_timeout_s", "1e300", "hardware.virtual.connect_timeout_s"),
        ("hardware.virtual.address", "\"not an address\"", "hardware.virtual.address"),
        ("hardware.comedi.valve_channels", "[0]", "comedi.valve_channels"),
        ("hardware.comedi.valve_channels", "[1, 1]", "hardware.comedi.valve_channels"),
        ("hardware.force.n_per_v", "0.0", "hardware.force.n_per_v"),
        ("hardware.bogus", "1", "bogus"),
    ] {
        let msg = load_error(key, value);
        assert!(msg.contains(named), "{key} = {value}: {msg}");
    }
}

#[test]
fn the_typed_settings_carry_the_documented_defaults() {
    let rig = Rig::builtin("desai2011", &[]).unwrap().unwrap();
    let h = rig.hardware_settings().unwrap();
    assert_eq!(h.backend.name(), "mock");
    assert_eq!((h.rt_priority, h.lock_memory, h.log_queue_ticks), (80, true, 16384));
    // soft upper limit: stroke − 2 mm
    assert!((h.safety.soft_max_m - (rig.cylinder.stroke_m - 0.002)).abs() < 1e-15);
    assert_eq!(h.virtual_.address, "127.0.0.1:47600");
}

#[test]
fn the_force_volt_map_round_trips_and_has_the_set_sensitivity() {
    let o = [("hardware.force.n_per_v".to_string(), "2.5".to_string()), ("hardware.force.offset_v".to_string(), "0.5".to_string())];
    let f = Rig::builtin("desai2011", &o).unwrap().unwrap().hardware_settings().unwrap().force;
    // 10 N at 2.5 N/V over a 0.5 V offset: 4.5 V
    assert!((f.volts(10.0) - 4.5).abs() < 1e-12);
    assert!((f.newtons(4.5) - 10.0).abs() < 1e-12);
    assert_eq!(f.newtons(0.5), 0.0);
}
