//! docs/ipc-layout.md against the code: every payload heading (type name, size, alignment,
//! version), every field row (offset, size, type, name, in order, none missing), every QoS
//! row (and the samples and bytes it implies), every enum table and every `NAME = value`
//! constant the document states. A number in the document that differs from the code fails
//! here, naming the line.

use core::mem::{align_of, offset_of, size_of, size_of_val};
use std::any::type_name_of_val;
use std::collections::HashMap;

use wtm_ipc::iceoryx2::prelude::ZeroCopySend;
use wtm_ipc::*;

const DOC: &str = include_str!("../../../docs/ipc-layout.md");

/// One field as the code has it.
#[derive(Debug, Clone, PartialEq, Eq)]
struct Field {
    offset: usize,
    size: usize,
    ty: String,
    name: String,
}

/// A payload as the code has it.
struct Payload {
    rust: &'static str,
    type_name: &'static str,
    size: usize,
    align: usize,
    version: Option<u32>,
    fields: Vec<Field>,
}

/// `wtm_ipc::payload::MeasuredCell` -> `MeasuredCell`, inside arrays too.
fn pretty(ty: &str) -> String {
    let mut s = ty.to_string();
    while let Some(pos) = s.find("::") {
        let start = s[..pos].rfind(|c: char| !(c.is_alphanumeric() || c == '_')).map_or(0, |i| i + 1);
        s.replace_range(start..pos + 2, "");
    }
    s
}

macro_rules! fields {
    ($t:ty, $value:expr; $($f:ident),* $(,)?) => {{
        let v = $value;
        vec![$(Field {
            offset: offset_of!($t, $f),
            size: size_of_val(&v.$f),
            ty: pretty(type_name_of_val(&v.$f)),
            name: stringify!($f).to_string(),
        }),*]
    }};
}

macro_rules! payload {
    ($t:ident, $version:expr; $($f:ident),* $(,)?) => {
        Payload {
            rust: stringify!($t),
            // SAFETY: type_name has no preconditions (the trait marks it unsafe to implement).
            type_name: unsafe { <$t as ZeroCopySend>::type_name() },
            size: size_of::<$t>(),
            align: align_of::<$t>(),
            version: $version,
            fields: fields!($t, wtm_ipc::boxed_zeroed::<$t>(); $($f),*),
        }
    };
}

fn payloads() -> Vec<Payload> {
    vec![
        Payload {
            rust: "IpcCell",
            // SAFETY: as above.
            type_name: unsafe { <IpcCell as ZeroCopySend>::type_name() },
            size: size_of::<IpcCell>(),
            align: align_of::<IpcCell>(),
            version: None,
            fields: fields!(wtm_belief::BeliefCell, wtm_belief::BeliefCell::default(); mean, var, corr_sd),
        },
        payload!(BeliefHeader, Some(BeliefHeader::VERSION); version, predicted, seq, source_measurement_seq,
            plan_seq, width, height, resolution_m, origin_x_m, origin_y_m, _reserved),
        payload!(MeasuredCell, None; index, reading, noise_var),
        payload!(CopterMeasurement, Some(CopterMeasurement::VERSION); version, camera_id, seq, x_m, y_m, z_m,
            yaw_rad, noise_var, cell_count, cells),
        payload!(MeasurementAck, Some(MeasurementAck::VERSION); version, status, seq, reason, _reserved, next_seq),
        payload!(RoverPath, Some(RoverPath::VERSION); version, predicted, seq, belief_seq, belief_plan_seq,
            mean_m, var, var_plan, j, j_plan, paper_j, surrogate_j, status, len, cells),
        payload!(Observation, None; x_m, y_m, z_m, footprint_side_m, noise_var),
        payload!(CopterPlan, Some(CopterPlan::VERSION); version, count, seq, rover_path_seq, belief_seq, value,
            observations, flight_len, status, flight_length_m, flight_path, iteration_state, iteration),
        payload!(Heartbeat, Some(Heartbeat::VERSION); version, process_id, pid, state, cycle_count,
            worst_cycle_ns, last_cycle_ns, allocations_since_startup, measurements_fused,
            measurements_rejected, loans_since_startup, pool_allocations_since_startup, pool_high_water,
            measurements_retried, measurements_duplicate, measurements_refused, next_measurement_seq),
        payload!(SupervisedProcess, None; index, state, pid, restarts, last_exit_code, last_exit_signal,
            since_heartbeat_ns, restart_in_ns, has_heartbeat, name_len, name, heartbeat),
        payload!(SupervisorStatus, Some(SupervisorStatus::VERSION); version, count, seq, uptime_ns,
            supervisor_pid, stopping, total_restarts, processes),
        payload!(SolSummary, None; sol, start_cell, rover_cell, cells_entered, driven_m, battery_wh,
            battery_end_wh, j_planned, omega_true_so_far, flew, rover_plans, has_schedule_value, image_count,
            schedule_value, budget_s, duration_s, energy_wh, value, flight_length_m, flight_len, _reserved,
            observations, flight_path),
        payload!(RoverState, Some(RoverState::VERSION); version, phase, request, sol, policy, draw,
            belief_version, plan_version, battery_quanta, flown, done, origin, flights, driven_m, energy_wh,
            j_initial, has_j_initial, driven_len, plan_len, sols_len, failed, _reserved, p, driven, plan, sols),
        payload!(SortieDecision, Some(SortieDecision::VERSION); version, fly, request, sol, image_count,
            energy_quanta, budget_s, duration_s, value, flight_length_m, has_schedule_value, flight_len,
            schedule_value, observations, flight_path),
    ]
}

fn num(s: &str) -> Option<u64> {
    s.trim().replace(',', "").parse().ok()
}

/// The cells of a markdown table row (`| a | b |`), trimmed.
fn cells(line: &str) -> Option<Vec<String>> {
    let l = line.trim();
    (l.starts_with('|') && l.ends_with('|') && l.len() > 1)
        .then(|| l[1..l.len() - 1].split('|').map(|c| c.trim().to_string()).collect())
}

/// The table rows (header and separator excluded) that follow line `from` up to the next
/// heading, with their line numbers.
fn table_after(lines: &[&str], from: usize) -> Vec<(usize, Vec<String>)> {
    let mut rows = Vec::new();
    let mut seen_separator = false;
    for (i, line) in lines.iter().enumerate().skip(from + 1) {
        if line.starts_with('#') {
            break;
        }
        let Some(c) = cells(line) else {
            if seen_separator && !rows.is_empty() {
                break;
            }
            continue;
        };
        if c.iter().all(|x| x.chars().all(|ch| ch == '-')) {
            seen_separator = true;
            continue;
        }
        if seen_separator {
            rows.push((i + 1, c));
        }
    }
    rows
}

/// `## Name — `type name` (N B, align A)` -> (name, type name, size, align).
fn payload_heading(line: &str) -> Option<(String, String, usize, usize)> {
    let rest = line.strip_prefix("## ")?;
    let (name, rest) = rest.split_once(" — `")?;
    let (type_name, rest) = rest.split_once("` (")?;
    let (size, rest) = rest.split_once(" B, align ")?;
    let align = rest.strip_suffix(')')?;
    Some((name.to_string(), type_name.to_string(), num(size)? as usize, num(align)? as usize))
}

#[test]
fn every_payload_table_matches_the_code() {
    let lines: Vec<&str> = DOC.lines().collect();
    let mut documented: HashMap<String, usize> = HashMap::new();
    for (i, line) in lines.iter().enumerate() {
        if line.starts_with("## ") && line.contains(" — `") {
            let (name, ..) = payload_heading(line)
                .unwrap_or_else(|| panic!("line {}: unreadable payload heading: {line}", i + 1));
            assert!(documented.insert(name.clone(), i).is_none(), "{name} documented twice");
        }
    }
    for p in payloads() {
        let at = *documented.get(p.rust).unwrap_or_else(|| panic!("{} is not documented", p.rust));
        let (_, type_name, size, align) = payload_heading(lines[at]).expect("heading");
        let line = at + 1;
        assert_eq!(type_name, p.type_name, "line {line}: type name of {}", p.rust);
        assert_eq!((size, align), (p.size, p.align), "line {line}: size and alignment of {}", p.rust);
        let doc_fields: Vec<(usize, Field, String)> = table_after(&lines, at)
            .into_iter()
            .map(|(n, c)| {
                assert_eq!(c.len(), 5, "line {n}: a field row has offset, size, type, field, meaning");
                let f = Field {
                    offset: num(&c[0]).unwrap_or_else(|| panic!("line {n}: offset")) as usize,
                    size: num(&c[1]).unwrap_or_else(|| panic!("line {n}: size")) as usize,
                    ty: c[2].clone(),
                    name: c[3].clone(),
                };
                (n, f, c[4].clone())
            })
            .collect();
        assert_eq!(doc_fields.len(), p.fields.len(), "line {line}: {} has {} fields", p.rust, p.fields.len());
        for ((n, doc, meaning), code) in doc_fields.iter().zip(&p.fields) {
            assert_eq!(doc, code, "line {n}: field of {}", p.rust);
            if doc.name == "version" {
                let v = p.version.expect("a versioned payload");
                assert_eq!(meaning.as_str(), v.to_string(), "line {n}: {}'s version", p.rust);
            }
        }
        // No padding, nothing left out: the fields tile the type.
        let mut end = 0;
        for f in &p.fields {
            assert_eq!(f.offset, end, "{}: a gap before {}", p.rust, f.name);
            end = f.offset + f.size;
        }
        assert_eq!(end, p.size, "{}: fields end at {end}", p.rust);
        let suffix = p.type_name.rsplit("::v").next().and_then(|v| v.parse::<u32>().ok());
        match p.version {
            Some(v) => assert_eq!(suffix, Some(v), "{}: type name and version move together", p.rust),
            None => assert!(suffix.is_some(), "{}: a versioned type name", p.rust),
        }
        documented.remove(p.rust);
    }
    assert!(documented.is_empty(), "documented but not in the code: {:?}", documented.keys());
    assert_eq!(IpcCell::VERSION, 2);
    assert!(!BeliefHeader::default().is_current_version(), "a zeroed header must be rejected");
}

/// Sample bytes per publisher: iceoryx2's 48-byte header, the user header and the payload,
/// rounded up to 8 bytes, times the samples.
fn sample_bytes(spec: &ServiceSpec, header: usize, payload: usize) -> usize {
    let chunk = (48 + header + payload).div_ceil(8) * 8;
    spec.qos.samples_per_publisher() * chunk
}

#[test]
fn the_qos_table_matches_the_services() {
    let belief_payload = 800 * 800 * size_of::<IpcCell>();
    let header = size_of::<BeliefHeader>();
    let specs: Vec<(ServiceSpec, usize)> = vec![
        (BELIEF, sample_bytes(&BELIEF, header, belief_payload)),
        (PREDICTED_BELIEF, sample_bytes(&PREDICTED_BELIEF, header, belief_payload)),
        (MEASUREMENTS, sample_bytes(&MEASUREMENTS, 0, size_of::<CopterMeasurement>())),
        (MEASUREMENT_ACK, sample_bytes(&MEASUREMENT_ACK, 0, size_of::<MeasurementAck>())),
        (ROVER_PATH, sample_bytes(&ROVER_PATH, 0, size_of::<RoverPath>())),
        (COPTER_PLAN, sample_bytes(&COPTER_PLAN, 0, size_of::<CopterPlan>())),
        (HEARTBEAT, sample_bytes(&HEARTBEAT, 0, size_of::<Heartbeat>())),
        (SUPERVISOR_STATUS, sample_bytes(&SUPERVISOR_STATUS, 0, size_of::<SupervisorStatus>())),
        (ROVER_STATE, sample_bytes(&ROVER_STATE, 0, size_of::<RoverState>())),
        (SORTIE, sample_bytes(&SORTIE, 0, size_of::<SortieDecision>())),
    ];
    let lines: Vec<&str> = DOC.lines().collect();
    let at = lines
        .iter()
        .position(|l| l.starts_with("| service | payload / user header |"))
        .expect("the QoS table");
    let rows = table_after(&lines, at.saturating_sub(1));
    let mut seen = Vec::new();
    for (n, c) in rows {
        assert_eq!(c.len(), 10, "line {n}: a QoS row has 10 columns");
        let name = c[0].trim_matches('`');
        let (spec, bytes) = specs
            .iter()
            .find(|(s, _)| s.name == name)
            .unwrap_or_else(|| panic!("line {n}: unknown service {name}"));
        let q = spec.qos;
        let limits: Vec<usize> = c[6].split('/').map(|x| num(x).expect("a number") as usize).collect();
        let doc = (
            num(&c[3]).map(|v| v as usize),
            num(&c[4]).map(|v| v as usize),
            num(&c[5]).map(|v| v as usize),
            limits,
            c[7].as_str() == "yes",
            num(&c[8]).map(|v| v as usize),
            num(&c[9]).map(|v| v as usize),
        );
        let code = (
            Some(q.history_size),
            Some(q.subscriber_max_buffer_size),
            Some(q.subscriber_max_borrowed_samples),
            vec![q.max_publishers, q.max_subscribers, q.max_nodes],
            q.enable_safe_overflow,
            Some(q.samples_per_publisher()),
            Some(*bytes),
        );
        assert_eq!(
            doc, code,
            "line {n}: QoS of {name} (history, buffer, borrowed, limits, overflow, samples, bytes)"
        );
        assert!(c[7] == "yes" || c[7] == "no", "line {n}: safe overflow is yes or no");
        assert_eq!(q.publisher_max_loaned_samples, 1, "{name}: the document says 1 loan");
        seen.push(name.to_string());
    }
    for (s, _) in &specs {
        assert!(seen.iter().any(|n| n == s.name), "{} has no QoS row", s.name);
    }
    let events = format!(
        "max {} notifiers, {} listeners, {} nodes",
        EVENT_QOS.max_notifiers, EVENT_QOS.max_listeners, EVENT_QOS.max_nodes
    );
    assert!(DOC.contains(&events), "the event QoS sentence must say: {events}");
    // The table's first seven rows are ALL_SERVICES, in order.
    assert_eq!(ALL_SERVICES.map(|s| s.name).to_vec(), seen[..7].to_vec());
}

/// The rows `| value | name | ... |` of the table under the heading `### <title>`.
fn value_table(title: &str) -> Vec<(usize, u32, String)> {
    let lines: Vec<&str> = DOC.lines().collect();
    let heading = format!("### {title}");
    let at = lines
        .iter()
        .position(|l| l.starts_with(&heading))
        .unwrap_or_else(|| panic!("no table `{heading}` in the document"));
    table_after(&lines, at)
        .into_iter()
        .map(|(n, c)| (n, num(&c[0]).unwrap_or_else(|| panic!("line {n}: a value")) as u32, c[1].clone()))
        .collect()
}

fn check_values(title: &str, code: &[(u32, &str)]) {
    let doc = value_table(title);
    assert_eq!(doc.len(), code.len(), "{title}: {} values in the code", code.len());
    for ((n, value, name), (v, nm)) in doc.iter().zip(code) {
        assert_eq!((*value, name.as_str()), (*v, *nm), "line {n}: {title}");
    }
}

macro_rules! consts {
    ($m:ident; $($c:ident),* $(,)?) => { [$(($m::$c, stringify!($c))),*] };
}

/// An enum's `(wire value, name)` pairs, in wire order.
macro_rules! wire {
    ($t:ty) => {
        <$t>::ALL.iter().map(|v| (v.wire(), v.name())).collect::<Vec<(u32, &str)>>()
    };
}

/// Every value of an enum reads back from the wire, and the value after the largest does not.
macro_rules! round_trip {
    ($($t:ty),* $(,)?) => {$(
        for v in <$t>::ALL {
            assert_eq!(<$t>::try_from(v.wire()), Ok(*v), "{}", stringify!($t));
        }
        let past = <$t>::ALL.iter().map(|v| v.wire()).max().unwrap_or(0) + 1;
        assert!(<$t>::try_from(past).is_err(), "{} accepts {past}", stringify!($t));
    )*};
}

#[test]
fn every_enum_table_matches_the_code() {
    check_values("AckStatus", &wire!(AckStatus));
    check_values("AckReason", &wire!(AckReason));
    check_values("Plan status", &wire!(PlanOutcome));
    check_values("Iteration state", &wire!(IterationState));
    check_values(
        "Process id",
        &consts!(process_id; SUPERVISOR, MAP_FUSION, ROVER_NAV, COPTER_SCHED, ROVER_DRIVE),
    );
    check_values("Rover phase", &wire!(RoverPhase));
    check_values("Campaign policy", &wire!(CampaignPolicy));
    check_values("Process state", &wire!(ProcessState));
    check_values("Supervised state", &wire!(SupervisedState));
    // The wire values round-trip, and nothing else is accepted.
    round_trip!(
        AckStatus,
        AckReason,
        PlanOutcome,
        IterationState,
        RoverPhase,
        CampaignPolicy,
        ProcessState,
        SupervisedState
    );
    assert!(AckStatus::try_from(0).is_err(), "AckStatus starts at 1");
    assert!(RoverPhase::try_from(0).is_err(), "RoverPhase starts at 1");
}

/// Every `` `NAME = value` `` of the document that names a constant of this crate.
#[test]
fn the_documented_constants_match_the_code() {
    let code: HashMap<&str, usize> = [
        ("MAX_CELLS_PER_MEASUREMENT", MAX_CELLS_PER_MEASUREMENT),
        ("MAX_PATH_CELLS", MAX_PATH_CELLS),
        ("MAX_IMAGES", MAX_IMAGES),
        ("MAX_FLIGHT_POINTS", MAX_FLIGHT_POINTS),
        ("MAX_SUPERVISED", MAX_SUPERVISED),
        ("MAX_PROCESS_NAME", MAX_PROCESS_NAME),
        ("MAX_UNANSWERED", MAX_UNANSWERED),
        ("ACK_BUFFER", ACK_BUFFER),
        ("MAX_CAMPAIGN_SOLS", MAX_CAMPAIGN_SOLS),
        ("ROVER_ODOMETRY_CAMERA", ROVER_ODOMETRY_CAMERA as usize),
    ]
    .into_iter()
    .collect();
    let mut checked = 0;
    for (i, line) in DOC.lines().enumerate() {
        for part in line.split('`').skip(1).step_by(2) {
            let Some((name, value)) = part.split_once(" = ") else { continue };
            if let Some(&v) = code.get(name) {
                assert_eq!(num(value), Some(v as u64), "line {}: {name}", i + 1);
                checked += 1;
            }
        }
    }
    assert!(checked >= code.len(), "each constant is stated at least once ({checked} found)");
    const { assert!(ACK_BUFFER > 7 * MAX_UNANSWERED, "the ack buffer holds 7 senders' windows and a READY") };
    const { assert!(MAX_UNANSWERED <= MEASUREMENTS.qos.subscriber_max_buffer_size) };
}

#[test]
fn cell_views_are_zero_copy() {
    let cells = [wtm_belief::BeliefCell::prior(1.0, 2.0), wtm_belief::BeliefCell::prior(3.0, 4.0)];
    let ipc = belief_as_cells(&cells);
    assert_eq!(ipc.as_ptr() as usize, cells.as_ptr() as usize);
    assert_eq!(cells_as_belief(ipc), &cells);
    let mut dst = [core::mem::MaybeUninit::<IpcCell>::uninit(); 2];
    assert!(write_cells(&mut dst, &cells));
    assert!(!write_cells(&mut dst[..1], &cells));
    assert_eq!(wtm_belief::CELL_BYTES, size_of::<IpcCell>(), "the fingerprint hashes the cell's bytes");
}

/// `boxed_zeroed` gives an all-zero payload on the heap (a 32 KiB one, which a stack copy
/// would not need to be).
#[test]
fn boxed_zeroed_is_all_zero() {
    let p = wtm_ipc::boxed_zeroed::<wtm_ipc::RoverPath>();
    assert_eq!((p.version, p.seq, p.len, p.status), (0, 0, 0, 0));
    assert!(p.cells.iter().all(|&c| c == 0));
    assert_eq!((p.mean_m, p.j), (0.0, 0.0));
}
