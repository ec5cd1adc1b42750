//! `[campaign]`: the shipped tables load, the table is optional, and every bad value is
//! refused with an error naming its key.

use std::path::{Path, PathBuf};

use wtm_scenario::{Scenario, ScenarioError};

fn config(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config").join(name)
}

fn text(name: &str) -> String {
    std::fs::read_to_string(config(name)).expect("readable")
}

/// `text` with the `[campaign]` line `key = ...` replaced by `key = value`.
fn with(text: &str, key: &str, value: &str) -> String {
    let start = text.find("[campaign]").expect("a [campaign] table");
    let at = start + text[start..].find(&format!("\n{key} = ")).expect("the key") + 1;
    let end = at + text[at..].find('\n').expect("a line end");
    format!("{}{key} = {value}{}", &text[..at], &text[end..])
}

#[test]
fn shipped_campaigns_load_and_the_table_is_optional() {
    for name in ["jezero.toml", "small.toml"] {
        let s = Scenario::load(&config(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        let c = s.campaign.expect("a [campaign] table");
        assert!(c.battery_initial_wh <= c.battery_wh && c.reserve_wh < c.battery_wh);
        assert!(c.rover_readings);
    }
    let s = Scenario::load(&config("jezero.toml")).expect("loads");
    let c = s.campaign.as_ref().expect("[campaign]");
    assert_eq!(
        (c.drive_per_sol_m, c.images_per_sortie, c.battery_wh, c.max_flight_s),
        (35.0, 3, 36.0, 170.0)
    );
    // Written back and read again, it is the same.
    let back = Scenario::from_toml_str(&s.to_toml_string().expect("toml"), "<round trip>").expect("reloads");
    assert_eq!(back.campaign, s.campaign);
    // Without the table the scenario still loads (plan, tables, launch need none).
    let jezero = text("jezero.toml");
    let cut = &jezero[..jezero.find("[campaign]").expect("table")];
    let s = Scenario::from_toml_str(cut, "<no campaign>").expect("loads without [campaign]");
    assert!(s.campaign.is_none());
}

#[test]
fn bad_campaign_values_name_their_key() {
    let base = text("jezero.toml");
    let cases: [(&str, &str, &str); 16] = [
        ("drive_per_sol_m", "0.1", "campaign.drive_per_sol_m"),
        ("drive_per_sol_m", "nan", "campaign.drive_per_sol_m"),
        ("rover_noise_var", "0.0", "campaign.rover_noise_var"),
        ("rover_noise_var", "1e-50", "campaign.rover_noise_var"),
        ("images_per_sortie", "0", "campaign.images_per_sortie"),
        ("images_per_sortie", "17", "campaign.images_per_sortie"),
        ("battery_wh", "-1.0", "campaign.battery_wh"),
        ("battery_initial_wh", "40.0", "campaign.battery_initial_wh"),
        ("reserve_wh", "36.0", "campaign.reserve_wh"),
        ("recharge_wh_per_sol", "-0.5", "campaign.recharge_wh_per_sol"),
        ("takeoff_wh", "inf", "campaign.takeoff_wh"),
        ("flight_w", "0.0", "campaign.flight_w"),
        ("max_flight_s", "15.0", "campaign.max_flight_s"),
        ("budget_levels", "0", "campaign.budget_levels"),
        ("max_sols", "0", "campaign.max_sols"),
        ("later_sortie_weight", "1.5", "campaign.later_sortie_weight"),
    ];
    for (key, value, named) in cases {
        let err = Scenario::from_toml_str(&with(&base, key, value), "<case>")
            .expect_err(&format!("{key} = {value} must be refused"));
        let msg = err.to_string();
        assert!(msg.contains(named), "{key} = {value}: the error does not name {named}: {msg}");
    }
    // An unknown key and a missing one are refused too, naming the key.
    let unknown = base.replace("[campaign]\n", "[campaign]\nbatery_wh = 36.0\n");
    let err = Scenario::from_toml_str(&unknown, "<case>").expect_err("unknown key");
    assert!(matches!(err, ScenarioError::Parse { .. }) && err.to_string().contains("batery_wh"), "{err}");
    let start = base.find("\nmax_sols = ").expect("key") + 1;
    let end = start + base[start..].find('\n').expect("line") + 1;
    let missing = format!("{}{}", &base[..start], &base[end..]);
    let err = Scenario::from_toml_str(&missing, "<case>").expect_err("missing key");
    assert!(err.to_string().contains("max_sols"), "{err}");
}
