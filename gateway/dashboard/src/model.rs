//! The dashboard's state, sans IO: fed each Zenoh sample (its key, payload bytes, sequence number
//! and the time it arrived), it keeps per rig the latest value of every plotted series, the nodes'
//! states, and the samples received and lost per key, and says when to push an update.
//!
//! What it does: decode the payloads with [`ehps_telemetry::schema::Payload::decode`]; decimate
//! each rig's updates to at most one per [`Hub::period_s`] (30 Hz by default): an update goes out
//! with a sample when the rig's last one is at least a period old, else the rig is marked pending
//! and [`Hub::poll`] sends it once the period has passed; each update carries, per series changed
//! since the last one, its latest value and time and the minimum and maximum over the samples in
//! between; count gaps in each key's sequence numbers (the 8-byte attachment,
//! [`ehps_telemetry::sequence_of`]) as losses; track rigs from the keys seen and the liveliness
//! tokens `ehps/<rig>/alive/gateway`, at most [`MAX_RIGS`] of them.
//!
//! What it does not do: any IO, timers or clocks: the caller passes `now_s` (any monotonic or
//! Unix time in s, the same throughout) and sends the [`Message`]s where it wants.

use std::collections::BTreeMap;

use ehps_telemetry::schema::{Key, Payload, StatusPayload};
use serde::Serialize;

/// The default shortest time between two updates of one rig, s (30 Hz).
pub const DEFAULT_PERIOD_S: f64 = 1.0 / 30.0;

/// A plotted series.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Series {
    /// Piston position, `sensors` `x_m`, m.
    X,
    /// Reference position, `controller` `x_ref_m`, m.
    XRef,
    /// Tracking error, `controller` `error_m`, m.
    Error,
    /// Bore-side pressure, `sensors` `p1_pa`, Pa.
    P1,
    /// Rod-side pressure, `sensors` `p2_pa`, Pa.
    P2,
    /// Pump speed command, `command` `speed_rad_s`, rad/s.
    Speed,
    /// Bus load, `bus` `bus_load`, a fraction.
    BusLoad,
}

impl Series {
    /// Number of series.
    pub const COUNT: usize = 7;
    /// Every series, in declaration order.
    pub const ALL: [Series; Series::COUNT] =
        [Series::X, Series::XRef, Series::Error, Series::P1, Series::P2, Series::Speed, Series::BusLoad];

    /// The series' name: the payload field it comes from.
    pub fn name(self) -> &'static str {
        match self {
            Series::X => "x_m",
            Series::XRef => "x_ref_m",
            Series::Error => "error_m",
            Series::P1 => "p1_pa",
            Series::P2 => "p2_pa",
            Series::Speed => "speed_rad_s",
            Series::BusLoad => "bus_load",
        }
    }
}

/// One series' value in an update: the latest sample, and the range of the samples since the
/// previous update.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Point {
    /// The latest sample's `t_s` (the gateway's Unix time at the frame), s.
    pub t_s: f64,
    /// The latest sample's value (the series' unit).
    pub v: f64,
    /// The smallest value since the previous update.
    pub min: f64,
    /// The largest value since the previous update.
    pub max: f64,
    /// Samples since the previous update (a count).
    pub n: u32,
}

impl Point {
    fn first(t_s: f64, v: f64) -> Self {
        Point { t_s, v, min: v, max: v, n: 1 }
    }

    fn add(&mut self, t_s: f64, v: f64) {
        self.t_s = t_s;
        self.v = v;
        self.min = self.min.min(v);
        self.max = self.max.max(v);
        self.n = self.n.saturating_add(1);
    }
}

/// A node's state, from its `status/<node>` sample.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct NodeView {
    /// The sample's `t_s`, s.
    pub t_s: f64,
    /// The state's name (`running`, `fault`, …).
    pub state: &'static str,
    /// Why the node tripped (`none` unless it did).
    pub trip_cause: &'static str,
    /// The fault bits (a bit set).
    pub fault_code: u16,
    /// The names of the fault bits set.
    pub faults: Vec<String>,
}

impl From<&StatusPayload> for NodeView {
    fn from(s: &StatusPayload) -> Self {
        NodeView {
            t_s: s.t_s,
            state: s.state.name(),
            trip_cause: s.trip_cause.name(),
            fault_code: s.fault_code,
            faults: s.faults.clone(),
        }
    }
}

/// Samples received and lost on one key, from its sequence numbers.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct KeyLoss {
    /// Samples received (a count).
    pub received: u64,
    /// Samples missing between the sequence numbers received (a count).
    pub lost: u64,
    /// The last sequence number received.
    #[serde(skip)]
    last: Option<u64>,
}

impl KeyLoss {
    /// Counts a sample with sequence number `seq` (`None`: no attachment, counted as received
    /// only). A number at or below the last one means the gateway restarted: the count goes on
    /// from it, nothing lost.
    pub fn on_sample(&mut self, seq: Option<u64>) {
        self.received = self.received.saturating_add(1);
        if let Some(seq) = seq {
            if let Some(last) = self.last {
                if seq > last {
                    // saturating: a publisher's jump to 2⁶⁴ − 1 had wrapped the sums below
                    self.lost = self.lost.saturating_add(seq - last - 1);
                }
            }
            self.last = Some(seq);
        }
    }
}

/// The loss figures of a rig in an update.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LossView {
    /// Samples received on every key (a count).
    pub received: u64,
    /// Samples lost on every key (a count).
    pub lost: u64,
    /// `lost / (received + lost)`, 0 before any sample (a fraction).
    pub rate: f64,
    /// The same per key suffix (`sensors`, `status/plant`, …).
    pub by_key: BTreeMap<&'static str, KeyLoss>,
}

/// What a rig's update carries.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Update {
    /// The rig's name (`ehps/<rig>/…`).
    pub rig: String,
    /// When the update was made (`now_s` of the call), s.
    pub at_s: f64,
    /// Updates of this rig so far, this one included (a count).
    pub n: u64,
    /// The series that changed since the previous update (every series seen, in a snapshot), by
    /// [`Series::name`].
    pub series: BTreeMap<&'static str, Point>,
    /// The plant's last status, if any.
    pub plant: Option<NodeView>,
    /// The controller's last status, if any.
    pub controller: Option<NodeView>,
    /// The active algorithm (`controller` payload), if seen.
    pub algorithm: Option<&'static str>,
    /// The CiA 402 drive's state (`drive` payload), if seen.
    pub drive_state: Option<String>,
    /// Samples received and lost.
    pub loss: LossView,
    /// Samples whose payload did not decode (a count).
    pub bad_payloads: u64,
    /// A snapshot for a page that just connected ([`Hub::snapshot`]), not a live update.
    pub snapshot: bool,
}

/// A rig as the rig selector lists it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RigInfo {
    /// The rig's name.
    pub rig: String,
    /// Its gateway's liveliness token is present.
    pub alive: bool,
    /// When the last sample arrived (`now_s`), `null` before any.
    pub last_sample_s: Option<f64>,
}

/// What the hub asks to send to the pages.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum Message {
    /// The rigs known, sorted by name (sent when one appears or its liveliness changes).
    Rigs {
        /// The rigs.
        rigs: Vec<RigInfo>,
    },
    /// A rig's decimated update.
    Update(Box<Update>),
}

impl Message {
    /// The message as compact JSON (what the pages receive).
    pub fn to_json(&self) -> String {
        // cannot fail: string keys and derived impls only (non-finite numbers become null)
        serde_json::to_string(self).unwrap_or_default()
    }
}

#[derive(Debug, Default)]
struct Rig {
    /// Pending points since the last update, by series.
    pending: [Option<Point>; Series::COUNT],
    /// The last value of every series (for snapshots).
    last: [Option<Point>; Series::COUNT],
    plant: Option<NodeView>,
    controller: Option<NodeView>,
    algorithm: Option<&'static str>,
    drive_state: Option<String>,
    loss: [KeyLoss; Key::COUNT],
    bad_payloads: u64,
    /// Something changed since the last update.
    dirty: bool,
    last_push_s: Option<f64>,
    updates: u64,
    alive: bool,
    last_sample_s: Option<f64>,
}

impl Rig {
    fn set(&mut self, series: Series, t_s: f64, v: f64) {
        let i = series as usize;
        match &mut self.pending[i] {
            Some(p) => p.add(t_s, v),
            slot @ None => *slot = Some(Point::first(t_s, v)),
        }
        self.last[i] = Some(Point::first(t_s, v));
    }

    fn apply(&mut self, payload: &Payload) {
        match payload {
            Payload::Sensors(s) => {
                self.set(Series::X, s.t_s, s.x_m);
                self.set(Series::P1, s.t_s, s.p1_pa);
                self.set(Series::P2, s.t_s, s.p2_pa);
            }
            Payload::Command(c) => self.set(Series::Speed, c.t_s, c.speed_rad_s),
            Payload::Controller(c) => {
                self.set(Series::XRef, c.t_s, c.x_ref_m);
                self.set(Series::Error, c.t_s, c.error_m);
                self.algorithm = Some(c.algorithm.name());
            }
            Payload::Status(s) => {
                let view = Some(NodeView::from(s));
                match payload.key() {
                    Key::StatusPlant => self.plant = view,
                    _ => self.controller = view,
                }
            }
            Payload::Bus(b) => self.set(Series::BusLoad, b.t_s, b.bus_load),
            Payload::Drive(d) => self.drive_state = d.state.clone(),
            Payload::Raw(_) => {}
        }
    }

    fn loss_view(&self) -> LossView {
        // saturating, and the rate in floating point: two keys' counts near 2⁶⁴ (a publisher's
        // jumping sequence numbers) had wrapped to a small `lost` and a rate of 0
        let received = self.loss.iter().fold(0u64, |a, l| a.saturating_add(l.received));
        let lost = self.loss.iter().fold(0u64, |a, l| a.saturating_add(l.lost));
        let all = received as f64 + lost as f64;
        let rate = if all == 0.0 { 0.0 } else { lost as f64 / all };
        let by_key = Key::ALL
            .into_iter()
            .filter(|k| self.loss[k.index()].received > 0)
            .map(|k| (k.suffix(), self.loss[k.index()]))
            .collect();
        LossView { received, lost, rate, by_key }
    }

    fn view(&self, rig: &str, now_s: f64, series: BTreeMap<&'static str, Point>) -> Update {
        Update {
            rig: rig.to_string(),
            at_s: now_s,
            n: self.updates,
            series,
            plant: self.plant.clone(),
            controller: self.controller.clone(),
            algorithm: self.algorithm,
            drive_state: self.drive_state.clone(),
            loss: self.loss_view(),
            bad_payloads: self.bad_payloads,
            snapshot: false,
        }
    }

    /// Takes the pending points into an update.
    fn push(&mut self, rig: &str, now_s: f64) -> Update {
        let series =
            Series::ALL.into_iter().filter_map(|s| self.pending[s as usize].take().map(|p| (s.name(), p))).collect();
        self.dirty = false;
        self.last_push_s = Some(now_s);
        self.updates += 1;
        self.view(rig, now_s, series)
    }

    fn due(&self, now_s: f64, period_s: f64) -> bool {
        self.dirty && self.last_push_s.is_none_or(|t| now_s - t >= period_s || now_s < t)
    }
}

/// The rig and key suffix of a key expression `ehps/<rig>/<suffix>`.
pub fn split_key(key_expr: &str) -> Option<(&str, &str)> {
    let rest = key_expr.strip_prefix("ehps/")?;
    let (rig, suffix) = rest.split_once('/')?;
    (!rig.is_empty() && !suffix.is_empty()).then_some((rig, suffix))
}

/// Rigs a hub keeps by default. Why a bound: any publisher under `ehps/*/**` names a rig by its
/// key, and each rig costs memory and a rig list sent to every page when it appears (a probe's
/// 3000 made-up rigs took the dashboard to 144 MB, the traffic growing with the square of the
/// count). A lab's rigs are tens.
pub const MAX_RIGS: usize = 256;

/// At the bound, a rig whose gateway token is gone and that has sent nothing for this long gives
/// its place to a new one (the longest silent first), so that names seen once do not keep a lab's
/// real rig out for the life of the process, s.
pub const STALE_RIG_S: f64 = 60.0;

/// Every rig's state; see the module's documentation.
#[derive(Debug)]
pub struct Hub {
    rigs: BTreeMap<String, Rig>,
    period_s: f64,
    max_rigs: usize,
    refused_rigs: u64,
}

impl Default for Hub {
    fn default() -> Self {
        Hub::new(DEFAULT_PERIOD_S)
    }
}

impl Hub {
    /// A hub that sends at most one update per rig every `period_s` seconds.
    pub fn new(period_s: f64) -> Self {
        Hub { rigs: BTreeMap::new(), period_s, max_rigs: MAX_RIGS, refused_rigs: 0 }
    }

    /// The same hub keeping at most `max_rigs` rigs (at least one): the samples and tokens of a
    /// rig beyond them are ignored and counted ([`Self::refused_rigs`]).
    pub fn with_max_rigs(self, max_rigs: usize) -> Self {
        Hub { max_rigs: max_rigs.max(1), ..self }
    }

    /// Samples and tokens ignored because they named a rig beyond the bound (a count).
    pub fn refused_rigs(&self) -> u64 {
        self.refused_rigs
    }

    /// The shortest time between two updates of a rig, s.
    pub fn period_s(&self) -> f64 {
        self.period_s
    }

    /// The rig of that name, added (and the rig list sent) when new; at the bound, in place of
    /// a stale rig (see [`STALE_RIG_S`]; only with the time, `now_s`, which a token does not
    /// bring), else `None`.
    fn rig_entry(&mut self, rig: &str, now_s: Option<f64>, out: &mut Vec<Message>) -> Option<&mut Rig> {
        if !self.rigs.contains_key(rig) {
            if self.rigs.len() >= self.max_rigs && !self.drop_stalest(now_s) {
                self.refused_rigs += 1;
                let n = self.refused_rigs;
                if n == 10u64.pow(n.ilog10()) {
                    // quoted: the name is whatever a publisher put in its key
                    tracing::warn!(
                        "dashboard: rig {rig:?} ignored: it keeps {} rigs, none of them stale ({n} samples or tokens \
                         of new rigs ignored so far)",
                        self.max_rigs
                    );
                }
                return None;
            }
            self.rigs.insert(rig.to_string(), Rig::default());
            out.push(Message::Rigs { rigs: self.rigs() });
        }
        self.rigs.get_mut(rig)
    }

    /// Drops the rig silent longest among those without a token and silent for [`STALE_RIG_S`]
    /// at `now_s`; whether there was one.
    fn drop_stalest(&mut self, now_s: Option<f64>) -> bool {
        let Some(now_s) = now_s else { return false };
        let last = |r: &Rig| r.last_sample_s.unwrap_or(f64::NEG_INFINITY);
        let stalest = self
            .rigs
            .iter()
            .filter(|(_, r)| !r.alive && now_s - last(r) >= STALE_RIG_S)
            .min_by(|a, b| last(a.1).total_cmp(&last(b.1)))
            .map(|(name, _)| name.clone());
        stalest.is_some_and(|name| self.rigs.remove(&name).is_some())
    }

    /// A sample received under `key_expr` (`ehps/<rig>/<suffix>`) with its payload bytes and its
    /// sequence number (`None` without a valid attachment), at `now_s`. Returns what to send: the
    /// rig list when the rig is new, the rig's update when one is due. Keys outside the schema
    /// are ignored; a payload that does not decode is counted in [`Update::bad_payloads`].
    pub fn on_sample(&mut self, key_expr: &str, payload: &[u8], seq: Option<u64>, now_s: f64) -> Vec<Message> {
        let mut out = Vec::new();
        let Some((rig_name, suffix)) = split_key(key_expr) else { return out };
        let Some(key) = Key::from_suffix(suffix) else { return out };
        let period_s = self.period_s;
        let Some(rig) = self.rig_entry(rig_name, Some(now_s), &mut out) else { return out };
        rig.loss[key.index()].on_sample(seq);
        rig.last_sample_s = Some(now_s);
        if key != Key::Raw {
            match Payload::decode(key, payload) {
                Ok(p) => rig.apply(&p),
                Err(e) => {
                    rig.bad_payloads += 1;
                    tracing::debug!("{key_expr}: {e}");
                }
            }
        }
        rig.dirty = true;
        if rig.due(now_s, period_s) {
            out.push(Message::Update(Box::new(rig.push(rig_name, now_s))));
        }
        out
    }

    /// A liveliness token `ehps/<rig>/alive/gateway` appeared (`alive`) or went. Returns the rig
    /// list when it changed.
    pub fn on_liveliness(&mut self, key_expr: &str, alive: bool) -> Vec<Message> {
        let mut out = Vec::new();
        let Some((rig_name, "alive/gateway")) = split_key(key_expr) else { return out };
        let Some(rig) = self.rig_entry(rig_name, None, &mut out) else { return out };
        if rig.alive != alive {
            rig.alive = alive;
            out.clear();
            out.push(Message::Rigs { rigs: self.rigs() });
        }
        out
    }

    /// The updates due at `now_s`: of each rig with something new whose last update is at least
    /// a period old.
    pub fn poll(&mut self, now_s: f64) -> Vec<Message> {
        let period_s = self.period_s;
        self.rigs
            .iter_mut()
            .filter(|(_, rig)| rig.due(now_s, period_s))
            .map(|(name, rig)| Message::Update(Box::new(rig.push(name, now_s))))
            .collect()
    }

    /// The rigs known, sorted by name.
    pub fn rigs(&self) -> Vec<RigInfo> {
        self.rigs
            .iter()
            .map(|(name, r)| RigInfo { rig: name.clone(), alive: r.alive, last_sample_s: r.last_sample_s })
            .collect()
    }

    /// What a page that connects now needs: the rig list, then per rig an update with the last
    /// value of every series seen (it does not count as an update of the rig).
    pub fn snapshot(&self, now_s: f64) -> Vec<Message> {
        let mut out = vec![Message::Rigs { rigs: self.rigs() }];
        for (name, rig) in &self.rigs {
            let series = Series::ALL.into_iter().filter_map(|s| rig.last[s as usize].map(|p| (s.name(), p))).collect();
            out.push(Message::Update(Box::new(Update { snapshot: true, ..rig.view(name, now_s, series) })));
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sensors(t: f64, x: f64) -> String {
        format!(r#"{{"t_s":{t},"counter":1,"x_m":{x},"p1_pa":2000000.0,"p2_pa":1500000.0,"lost_frames":0}}"#)
    }

    fn updates(messages: &[Message]) -> Vec<&Update> {
        messages
            .iter()
            .filter_map(|m| match m {
                Message::Update(u) => Some(u.as_ref()),
                Message::Rigs { .. } => None,
            })
            .collect()
    }

    /// Beyond the bound a new rig's samples and tokens are ignored and counted; the rigs kept
    /// go on as before; a rig silent for [`STALE_RIG_S`] without a token gives its place.
    #[test]
    fn rigs_beyond_the_bound_are_ignored_and_counted() {
        let mut hub = Hub::new(0.0).with_max_rigs(2);
        for rig in ["a", "b"] {
            let out = hub.on_sample(&format!("ehps/{rig}/sensors"), sensors(0.1, 0.2).as_bytes(), Some(0), 1.0);
            assert!(matches!(&out[0], Message::Rigs { .. }), "{out:?}");
        }
        assert!(hub.on_sample("ehps/c/sensors", sensors(0.1, 0.2).as_bytes(), Some(0), 1.0).is_empty());
        assert!(hub.on_liveliness("ehps/d/alive/gateway", true).is_empty());
        assert_eq!((hub.rigs().len(), hub.refused_rigs()), (2, 2));
        let out = hub.on_sample("ehps/a/sensors", sensors(0.2, 0.3).as_bytes(), Some(1), 2.0);
        assert!(updates(&out).len() == 1 && hub.on_liveliness("ehps/b/alive/gateway", true).len() == 1, "{out:?}");
        assert_eq!(Hub::default().max_rigs, MAX_RIGS);
        // a (last sample at 2 s) goes stale at 62 s; b has its token, so it stays
        let late =
            |hub: &mut Hub, now_s: f64| hub.on_sample("ehps/c/sensors", sensors(0.3, 0.2).as_bytes(), Some(1), now_s);
        assert!(late(&mut hub, 2.0 + STALE_RIG_S - 1.0).is_empty(), "a is not stale yet");
        let out = late(&mut hub, 2.0 + STALE_RIG_S);
        assert!(
            matches!(&out[0], Message::Rigs { rigs } if rigs.iter().map(|r| r.rig.as_str()).eq(["b", "c"])),
            "{out:?}"
        );
        assert_eq!(hub.refused_rigs(), 3);
    }

    #[test]
    fn keys_split_into_rig_and_suffix() {
        assert_eq!(split_key("ehps/rig1/status/plant"), Some(("rig1", "status/plant")));
        assert_eq!(split_key("ehps/rig1"), None);
        assert_eq!(split_key("other/rig1/sensors"), None);
        assert_eq!(split_key("ehps//sensors"), None);
    }

    #[test]
    fn a_new_rig_is_announced_and_its_first_sample_pushed_at_once() {
        let mut hub = Hub::default();
        let out = hub.on_sample("ehps/a/sensors", sensors(10.0, 0.25).as_bytes(), Some(0), 0.0);
        assert!(matches!(&out[0], Message::Rigs { rigs } if rigs.len() == 1 && rigs[0].rig == "a"));
        let u = updates(&out);
        assert_eq!(u.len(), 1);
        assert_eq!(u[0].series["x_m"], Point { t_s: 10.0, v: 0.25, min: 0.25, max: 0.25, n: 1 });
        assert_eq!(u[0].series["p1_pa"].v, 2.0e6);
        assert!(!u[0].series.contains_key("speed_rad_s"), "only the series that changed");
    }

    /// 1 kHz in for 2 s: at most 30 updates a second go out, and each carries the latest value
    /// and the range of the samples it stands for.
    #[test]
    fn a_1khz_stream_is_decimated_to_30_hz_with_min_and_max() {
        let mut hub = Hub::default();
        let mut pushed = Vec::new();
        let mut samples = 0u32;
        for i in 0..2000u64 {
            let now = i as f64 * 1e-3;
            let x = (now * 3.0).sin() * 0.1 + 0.25;
            samples += 1;
            pushed.extend(hub.on_sample("ehps/a/sensors", sensors(now, x).as_bytes(), Some(i), now));
            if i % 5 == 0 {
                pushed.extend(hub.poll(now));
            }
        }
        pushed.extend(hub.poll(10.0));
        let u = updates(&pushed);
        assert!(u.len() <= 61 && u.len() >= 55, "{} updates in 2 s", u.len());
        for pair in u.windows(2) {
            assert!(pair[1].at_s - pair[0].at_s >= DEFAULT_PERIOD_S - 1e-12);
        }
        let n: u32 = u.iter().map(|u| u.series["x_m"].n).sum();
        assert_eq!(n, samples, "every sample is in exactly one update");
        let last = u[u.len() - 1].series["x_m"];
        assert!((last.v - ((1.999f64 * 3.0).sin() * 0.1 + 0.25)).abs() < 1e-12, "the latest value");
        for w in &u {
            let p = w.series["x_m"];
            assert!(p.min <= p.v && p.v <= p.max);
        }
        assert_eq!(u[u.len() - 1].loss.lost, 0);
    }

    #[test]
    fn a_pending_change_goes_out_on_poll_once_the_period_has_passed() {
        let mut hub = Hub::new(0.1);
        assert_eq!(updates(&hub.on_sample("ehps/a/sensors", sensors(1.0, 0.1).as_bytes(), Some(0), 0.0)).len(), 1);
        assert!(updates(&hub.on_sample("ehps/a/sensors", sensors(1.01, 0.2).as_bytes(), Some(1), 0.01)).is_empty());
        assert!(hub.poll(0.05).is_empty(), "too early");
        let out = hub.poll(0.1);
        let u = updates(&out);
        assert_eq!((u.len(), u[0].series["x_m"].v, u[0].n), (1, 0.2, 2));
        assert!(hub.poll(1.0).is_empty(), "nothing new");
    }

    #[test]
    fn gaps_in_the_sequence_are_losses_per_key_and_a_restart_is_not() {
        let mut k = KeyLoss::default();
        for seq in [0, 1, 2, 5, 6, 10] {
            k.on_sample(Some(seq));
        }
        assert_eq!((k.received, k.lost), (6, 5));
        k.on_sample(Some(0)); // the gateway restarted
        k.on_sample(Some(1));
        k.on_sample(None);
        assert_eq!((k.received, k.lost), (9, 5));

        let mut hub = Hub::new(0.0);
        let status = r#"{"t_s":1.0,"node":"plant","state":"running","trip_cause":"none","fault_code":0,"faults":[]}"#;
        hub.on_sample("ehps/a/status/plant", status.as_bytes(), Some(0), 0.0);
        hub.on_sample("ehps/a/status/plant", status.as_bytes(), Some(3), 0.1); // 2 lost
        hub.on_sample("ehps/a/raw", b"(1.000000) inproc 101#00", Some(7), 0.2); // first: nothing lost
        let out = hub.on_sample("ehps/a/raw", b"(1.000000) inproc 101#00", Some(8), 0.3);
        let u = updates(&out)[0];
        assert_eq!((u.loss.received, u.loss.lost), (4, 2));
        assert!((u.loss.rate - 2.0 / 6.0).abs() < 1e-12);
        assert_eq!(u.loss.by_key["status/plant"].lost, 2);
        assert_eq!(u.loss.by_key["raw"].lost, 0);

        // Defect: sequence numbers 0 then 2⁶⁴ − 1 on two keys wrapped the sum to a small count
        // and the rate to 0
        let mut hub = Hub::new(0.0);
        let mut last = Vec::new();
        for key in ["status/plant", "status/controller"] {
            for seq in [0, u64::MAX] {
                last = hub.on_sample(&format!("ehps/b/{key}"), status.as_bytes(), Some(seq), 0.1);
            }
        }
        let u = updates(&last)[0];
        assert_eq!(u.loss.lost, u64::MAX, "saturated, not wrapped");
        assert!(u.loss.rate > 0.999, "{}", u.loss.rate);
        assert_eq!(u.plant.as_ref().map(|p| p.state), Some("running"));
    }

    #[test]
    fn rigs_are_kept_apart_and_each_is_decimated_on_its_own() {
        let mut hub = Hub::default();
        hub.on_sample("ehps/a/sensors", sensors(1.0, 0.1).as_bytes(), Some(0), 0.0);
        let out = hub.on_sample("ehps/b/sensors", sensors(1.0, 0.3).as_bytes(), Some(0), 0.001);
        assert!(matches!(&out[0], Message::Rigs { rigs } if rigs.iter().map(|r| r.rig.as_str()).eq(["a", "b"])));
        assert_eq!(updates(&out)[0].rig, "b", "b's first update is not held back by a's");
    }

    #[test]
    fn every_payload_lands_where_the_page_reads_it() {
        let mut hub = Hub::new(0.0);
        let controller = r#"{"t_s":2.0,"algorithm":"proposed","x_ref_m":0.3,"error_m":0.001,"sliding_surface_m_s":0.0,"outer_gains":null,"inner_gains":null}"#;
        let command = r#"{"t_s":2.0,"counter":3,"speed_rad_s":-12.5,"enable":true,"lost_frames":0}"#;
        let status = r#"{"t_s":2.0,"node":"controller","state":"fault","trip_cause":"sensors_timeout","fault_code":1,"faults":["sensors_timeout"]}"#;
        let bus = r#"{"t_s":2.0,"window_s":1.0,"frames_per_s":{"0x101":1000.0},"bus_load":0.262,"bitrate_bit_s":1000000.0,"frames_by_class":{"ok":1,"lost_frames":0,"wrong_length":0,"bad_crc":0,"repeated_counter":0,"wrong_sequence":0,"out_of_range":0,"unknown_id":0},"queue_drops":0}"#;
        for (key, text) in
            [("controller", controller), ("command", command), ("status/controller", status), ("bus", bus)]
        {
            hub.on_sample(&format!("ehps/a/{key}"), text.as_bytes(), Some(0), 0.0);
        }
        hub.on_sample("ehps/a/sensors", b"{not json", Some(1), 0.0);
        hub.on_sample("ehps/a/unknown", b"{}", Some(1), 0.0);
        let out = hub.snapshot(1.0);
        let u = updates(&out)[0];
        assert_eq!(u.series["x_ref_m"].v, 0.3);
        assert_eq!(u.series["error_m"].v, 0.001);
        assert_eq!(u.series["speed_rad_s"].v, -12.5);
        assert_eq!(u.series["bus_load"].v, 0.262);
        assert_eq!(u.algorithm, Some("proposed"));
        let c = u.controller.as_ref().map(|c| (c.state, c.trip_cause, c.faults.clone()));
        assert_eq!(c, Some(("fault", "sensors_timeout", vec!["sensors_timeout".to_string()])));
        assert_eq!(u.bad_payloads, 1);
        assert_eq!(u.loss.received, 5, "the unknown key is not counted");
        let json = Message::Update(Box::new(u.clone())).to_json();
        assert!(json.starts_with(r#"{"type":"update","rig":"a""#), "{json}");
    }

    #[test]
    fn liveliness_marks_rigs_alive_and_gone() {
        let mut hub = Hub::default();
        let out = hub.on_liveliness("ehps/r1/alive/gateway", true);
        assert!(matches!(&out[..], [Message::Rigs { rigs }] if rigs[0].alive && rigs[0].last_sample_s.is_none()));
        assert!(hub.on_liveliness("ehps/r1/alive/gateway", true).is_empty(), "no change");
        assert!(hub.on_liveliness("ehps/r1/sensors", true).is_empty(), "not a token");
        let out = hub.on_liveliness("ehps/r1/alive/gateway", false);
        assert!(matches!(&out[..], [Message::Rigs { rigs }] if !rigs[0].alive));
        assert!(updates(&hub.snapshot(0.0)).iter().all(|u| u.series.is_empty()));
    }
}
