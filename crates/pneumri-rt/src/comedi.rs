//! The `comedi` backend: a DAQ card (the paper's Sensoray 626) through
//! comedilib, loaded at run time with `libloading` so the project builds and
//! tests without it.
//!
//! Uses: `comedi_open`, `comedi_close`, `comedi_data_read`, `comedi_data_write`,
//! `comedi_get_maxdata`, `comedi_get_range`, `comedi_to_phys`,
//! `comedi_from_phys`, `comedi_errno`, `comedi_strerror` (comedilib 0.10+
//! signatures). The encoder counter is `counter_bits` wide and wraps; each read
//! is unwrapped against the previous one. Valve volts are converted to codes
//! with the card's own range; chamber pressures are not measured on the rig.
//! `configure` checks that the card's ranges and resolutions are the rig's
//! `[daq]` (the command path quantizes with those), and a failed comedilib call
//! in the loop is a `Status::Error`, which the supervisor turns into a
//! `hardware_error` fault.
//!
//! Tested against a stand-in comedilib (tests/stand_in_comedi.c).

use std::ffi::{c_char, c_double, c_int, c_uint, c_void, CStr, CString};

use libloading::Library;
use pneumri_core::daq::unwrap_counter;
use pneumri_core::Rig;

use crate::config::ComediSettings;
use crate::hardware::{Commands, Hardware, Readings, Status};
use crate::RtError;

type LsamplT = c_uint;

/// `comedi_range` of comedilib.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct ComediRange {
    pub min: c_double,
    pub max: c_double,
    pub unit: c_uint,
}

type OpenFn = unsafe extern "C" fn(*const c_char) -> *mut c_void;
type CloseFn = unsafe extern "C" fn(*mut c_void) -> c_int;
type DataReadFn = unsafe extern "C" fn(*mut c_void, c_uint, c_uint, c_uint, c_uint, *mut LsamplT) -> c_int;
type DataWriteFn = unsafe extern "C" fn(*mut c_void, c_uint, c_uint, c_uint, c_uint, LsamplT) -> c_int;
type MaxdataFn = unsafe extern "C" fn(*mut c_void, c_uint, c_uint) -> LsamplT;
type RangeFn = unsafe extern "C" fn(*mut c_void, c_uint, c_uint, c_uint) -> *mut ComediRange;
type ToPhysFn = unsafe extern "C" fn(LsamplT, *const ComediRange, LsamplT) -> c_double;
type FromPhysFn = unsafe extern "C" fn(c_double, *const ComediRange, LsamplT) -> LsamplT;
type ErrnoFn = unsafe extern "C" fn() -> c_int;
type StrerrorFn = unsafe extern "C" fn(c_int) -> *const c_char;

struct Api {
    open: OpenFn,
    close: CloseFn,
    data_read: DataReadFn,
    data_write: DataWriteFn,
    get_maxdata: MaxdataFn,
    get_range: RangeFn,
    to_phys: ToPhysFn,
    from_phys: FromPhysFn,
    errno: ErrnoFn,
    strerror: StrerrorFn,
    _lib: Library,
}

impl Api {
    fn load(name: &str) -> Result<Api, String> {
        // SAFETY: loading a shared library runs its initialisers; comedilib's are benign.
        let lib = unsafe { Library::new(name) }.map_err(|e| format!("cannot load comedilib \"{name}\" ({e}); install comedilib or set hardware.comedi.library"))?;
        macro_rules! sym {
            ($n:literal, $t:ty) => {{
                // SAFETY: the symbol has the comedilib signature `$t`.
                let s: libloading::Symbol<$t> = unsafe { lib.get(concat!($n, "\0").as_bytes()) }.map_err(|e| format!("{name}: missing {} ({e})", $n))?;
                *s
            }};
        }
        Ok(Api {
            open: sym!("comedi_open", OpenFn),
            close: sym!("comedi_close", CloseFn),
            data_read: sym!("comedi_data_read", DataReadFn),
            data_write: sym!("comedi_data_write", DataWriteFn),
            get_maxdata: sym!("comedi_get_maxdata", MaxdataFn),
            get_range: sym!("comedi_get_range", RangeFn),
            to_phys: sym!("comedi_to_phys", ToPhysFn),
            from_phys: sym!("comedi_from_phys", FromPhysFn),
            errno: sym!("comedi_errno", ErrnoFn),
            strerror: sym!("comedi_strerror", StrerrorFn),
            _lib: lib,
        })
    }

    fn last_error(&self) -> String {
        // SAFETY: comedi_strerror returns a static string for any errno.
        unsafe {
            let p = (self.strerror)((self.errno)());
            if p.is_null() {
                "unknown error".into()
            } else {
                CStr::from_ptr(p).to_string_lossy().into_owned()
            }
        }
    }
}

#[derive(Clone, Copy)]
struct Chan {
    subdev: c_uint,
    chan: c_uint,
    range: c_uint,
    maxdata: LsamplT,
    phys: ComediRange,
}

/// The comedi backend.
pub struct ComediHardware {
    settings: ComediSettings,
    counter_bits: u32,
    daq: pneumri_core::rig::Daq,
    api: Option<Api>,
    dev: *mut c_void,
    valves: [Option<Chan>; 2],
    force: Option<Chan>,
    /// the valves' pressure monitors (None: not wired) and their volts → Pa scale
    valve_monitors: [Option<Chan>; 2],
    valve_map: pneumri_core::daq::ValveMap,
    counts: i64,
    first: bool,
}

// SAFETY: the device handle is used from one thread at a time (the loop thread owns the backend).
unsafe impl Send for ComediHardware {}

impl ComediHardware {
    pub fn new(settings: ComediSettings, rig: &Rig) -> Result<Self, RtError> {
        Ok(ComediHardware { settings, counter_bits: rig.encoder.counter_bits, daq: rig.daq.clone(), api: None, dev: std::ptr::null_mut(), valves: [None, None], force: None, valve_monitors: [None, None], valve_map: pneumri_core::daq::ValveMap::from_rig(rig), counts: 0, first: true })
    }

    fn chan(&self, api: &Api, subdev: u32, chan: u32, range: u32, what: &str) -> Result<Chan, String> {
        // SAFETY: dev is an open comedi device.
        unsafe {
            let maxdata = (api.get_maxdata)(self.dev, subdev, chan);
            if maxdata == 0 {
                return Err(format!("{what}: subdevice {subdev} channel {chan}: {}", api.last_error()));
            }
            let r = (api.get_range)(self.dev, subdev, chan, range);
            if r.is_null() {
                return Err(format!("{what}: subdevice {subdev} channel {chan} range {range}: {}", api.last_error()));
            }
            Ok(Chan { subdev, chan, range, maxdata, phys: *r })
        }
    }

    fn close(&mut self) {
        if let Some(api) = &self.api {
            if !self.dev.is_null() {
                // SAFETY: closing the device we opened.
                unsafe { (api.close)(self.dev) };
            }
        }
        self.dev = std::ptr::null_mut();
    }
}

impl Drop for ComediHardware {
    fn drop(&mut self) {
        self.close();
    }
}

impl Hardware for ComediHardware {
    fn name(&self) -> &'static str {
        "comedi"
    }

    fn configure(&mut self) -> Result<(), String> {
        let api = Api::load(&self.settings.library)?;
        let dev_c = CString::new(self.settings.device.clone()).map_err(|_| "hardware.comedi.device contains a NUL byte".to_string())?;
        // SAFETY: valid C string.
        let dev = unsafe { (api.open)(dev_c.as_ptr()) };
        if dev.is_null() {
            return Err(format!("comedi_open(\"{}\"): {}", self.settings.device, api.last_error()));
        }
        self.dev = dev;
        let s = self.settings.clone();
        let v0 = self.chan(&api, s.ao_subdevice, s.valve_channels[0], s.ao_range, "valve 1 output")?;
        let v1 = self.chan(&api, s.ao_subdevice, s.valve_channels[1], s.ao_range, "valve 2 output")?;
        let f = self.chan(&api, s.ai_subdevice, s.force_channel, s.ai_range, "force input")?;
        let d = &self.daq;
        for (c, what, key, bits, lo, hi) in [
            (&v0, "valve 1 output", "ao", d.ao_bits, d.ao_min_v, d.ao_max_v),
            (&v1, "valve 2 output", "ao", d.ao_bits, d.ao_min_v, d.ao_max_v),
            (&f, "force input", "ai", d.ai_bits, d.ai_min_v, d.ai_max_v),
        ] {
            let card_bits = 32 - c.maxdata.leading_zeros();
            if card_bits != bits || c.phys.min != lo || c.phys.max != hi {
                return Err(format!(
                    "daq.{key}_bits/{key}_min_v/{key}_max_v: got {bits} bits over [{lo}, {hi}] V; allowed: the card's {what} \
                     (subdevice {} channel {} range {}): {card_bits} bits (maxdata {:#x}) over [{}, {}] V",
                    c.subdev, c.chan, c.range, c.maxdata, c.phys.min, c.phys.max
                ));
            }
        }
        // SAFETY: dev is open.
        let cmax = unsafe { (api.get_maxdata)(self.dev, s.counter_subdevice, s.counter_channel) };
        if cmax == 0 {
            return Err(format!("encoder counter: subdevice {} channel {}: {}", s.counter_subdevice, s.counter_channel, api.last_error()));
        }
        let bits = 32 - cmax.leading_zeros();
        if bits != self.counter_bits {
            return Err(format!("encoder.counter_bits: got {}; allowed: {bits} (the counter's maxdata is {cmax:#x})", self.counter_bits));
        }
        self.valves = [Some(v0), Some(v1)];
        self.force = Some(f);
        for (i, &ch) in s.valve_pressure_channels.iter().enumerate().take(2) {
            self.valve_monitors[i] = Some(self.chan(&api, s.ai_subdevice, ch, s.ai_range, if i == 0 { "valve 1 pressure input" } else { "valve 2 pressure input" })?);
        }
        self.api = Some(api);
        Ok(())
    }

    fn activate(&mut self) -> Result<(), String> {
        self.first = true;
        Ok(())
    }

    fn deactivate(&mut self) -> Result<(), String> {
        Ok(())
    }

    fn read(&mut self, _t: f64, _p: f64, out: &mut Readings) -> Status {
        let Some(api) = self.api.as_ref() else { return Status::Error("not_configured") };
        let s = &self.settings;
        let mut raw: LsamplT = 0;
        // SAFETY: dev is open; raw is a valid out pointer.
        if unsafe { (api.data_read)(self.dev, s.counter_subdevice, s.counter_channel, 0, s.aref, &mut raw) } < 0 {
            return Status::Error("comedi_data_read(counter) failed");
        }
        self.counts = if self.first {
            self.first = false;
            unwrap_counter(0, raw as u64, self.counter_bits)
        } else {
            unwrap_counter(self.counts, raw as u64, self.counter_bits)
        };
        out.counts = self.counts;
        if let Some(f) = self.force {
            let mut v: LsamplT = 0;
            // SAFETY: as above.
            if unsafe { (api.data_read)(self.dev, f.subdev, f.chan, f.range, s.aref, &mut v) } < 0 {
                return Status::Error("comedi_data_read(force) failed");
            }
            // SAFETY: phys is the range comedilib gave for this channel.
            out.force_volts = unsafe { (api.to_phys)(v, &f.phys, f.maxdata) };
        }
        for (i, m) in self.valve_monitors.iter().enumerate() {
            let Some(c) = m else { continue };
            let mut v: LsamplT = 0;
            // SAFETY: as above.
            if unsafe { (api.data_read)(self.dev, c.subdev, c.chan, c.range, s.aref, &mut v) } < 0 {
                return Status::Error("comedi_data_read(valve pressure) failed");
            }
            // SAFETY: as above. A rail reads NaN (comedilib), which the motion watch ignores.
            out.valve_pressure_pa[i] = self.valve_map.pressure_for(unsafe { (api.to_phys)(v, &c.phys, c.maxdata) });
        }
        Status::Ok
    }

    fn write(&mut self, _t: f64, _p: f64, cmd: &Commands) -> Status {
        let Some(api) = self.api.as_ref() else { return Status::Error("not_configured") };
        for (i, ch) in self.valves.iter().enumerate() {
            let Some(c) = ch else { continue };
            let v = cmd.valve_volts[i].clamp(c.phys.min, c.phys.max);
            // SAFETY: dev open, range valid.
            let code = unsafe { (api.from_phys)(v, &c.phys, c.maxdata) };
            if unsafe { (api.data_write)(self.dev, c.subdev, c.chan, c.range, self.settings.aref, code) } < 0 {
                return Status::Error("comedi_data_write(valve) failed");
            }
        }
        Status::Ok
    }

    fn reset(&mut self) {
        self.close();
        self.api = None;
    }
}

/// The last comedilib error text, for diagnostics in tests and tools.
pub fn describe_load_error(library: &str) -> Option<String> {
    Api::load(library).err()
}
