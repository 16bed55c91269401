//! One test per kind of validation error: each checks that the message names the file, the
//! field and what would be valid.

use hmas_model::Model;

const FIG3: &str = include_str!("../../scenarios/paper-fig3.toml");

/// Loads `text` and returns the error message, failing if it loads.
fn error_of(text: &str) -> String {
    match Model::load(text, "test.toml") {
        Ok(_) => panic!("the scenario should not load"),
        Err(e) => {
            let msg = e.to_string();
            assert!(msg.starts_with("test.toml"), "names the file: {msg}");
            msg
        }
    }
}

fn fig3_with(from: &str, to: &str) -> String {
    assert!(FIG3.contains(from), "the base scenario contains {from:?}");
    FIG3.replacen(from, to, 1)
}

#[test]
fn the_base_scenario_loads() {
    let m = Model::load(FIG3, "fig3").unwrap();
    assert_eq!(m.agents(), 4);
    assert_eq!(m.ticks, 30_000);
}

#[test]
fn asymmetric_j_names_the_entry() {
    let msg = error_of(&fig3_with(
        "J1 = [[-0.6, 0.3, 0.0, 0.3]",
        "J1 = [[-0.6, 0.2, 0.0, 0.4]",
    ));
    assert!(
        msg.contains("coupling.matrices.J1[1][2]") && msg.contains("symmetric"),
        "{msg}"
    );
}

#[test]
fn negative_off_diagonal_j_is_refused() {
    let text = fig3_with(
        "J1 = [[-0.6, 0.3, 0.0, 0.3], [0.3, -0.6, 0.3, 0.0], [0.0, 0.3, -0.6, 0.3]",
        "J1 = [[-0.3, 0.3, -0.3, 0.3], [0.3, -0.6, 0.3, 0.0], [-0.3, 0.3, -0.3, 0.3]",
    );
    let msg = error_of(&text);
    assert!(
        msg.contains("coupling.matrices.J1[1][3]") && msg.contains("≥ 0"),
        "{msg}"
    );
}

#[test]
fn rows_of_j_must_sum_to_zero() {
    let msg = error_of(&fig3_with("J2 = [[-0.9,", "J2 = [[-0.8,"));
    assert!(
        msg.contains("coupling.matrices.J2[1]") && msg.contains("sum to 0"),
        "{msg}"
    );
}

#[test]
fn contradicting_pairs_break_antisymmetry() {
    let msg = error_of(&fig3_with(
        "{ i = 1, j = 3, delta = [\"sqrt(2)\", 0.0] },",
        "{ i = 1, j = 3, delta = [\"sqrt(2)\", 0.0] },\n  { i = 3, j = 1, delta = [\"sqrt(2)\", 0.0] },",
    ));
    assert!(
        msg.contains("formations.square.pairs[6].delta") && msg.contains("antisymmetric"),
        "{msg}"
    );
}

#[test]
fn inconsistent_pairs_name_the_triple() {
    let msg = error_of(&fig3_with(
        "{ i = 1, j = 3, delta = [\"sqrt(2)\", 0.0] }",
        "{ i = 1, j = 3, delta = [1.5, 0.0] }",
    ));
    assert!(
        msg.contains("formations.square.pairs") && msg.contains("(1, 2, 3)"),
        "{msg}"
    );
}

#[test]
fn constraint_5_names_the_s_where_phi_fails() {
    let msg = error_of(&fig3_with("s_r = 0.69", "s_r = 50.0"));
    assert!(
        msg.contains("field `law`") && msg.contains("constraint (5)") && msg.contains("at s ="),
        "{msg}"
    );
}

#[test]
fn l_a_must_exceed_l_r() {
    let msg = error_of(&fig3_with("l_a = 0.31", "l_a = 0.29"));
    assert!(
        msg.contains("law.l_a") && msg.contains("L_a > L_r"),
        "{msg}"
    );
}

#[test]
fn unstable_dt_says_the_largest_stable_dt() {
    let msg = error_of(&fig3_with("dt = 0.001", "dt = 0.005"));
    assert!(
        msg.contains("field `dt` = 0.005") && msg.contains("largest stable dt is 2.7"),
        "{msg}"
    );
}

#[test]
fn duplicate_edges_are_refused() {
    let text = fig3_with(
        "initial = \"square\"",
        "initial = \"square\"\nedges = [{ from = \"square\", event = \"go\", to = \"square\" }, { from = \"square\", event = \"go\", to = \"square\" }]",
    );
    let msg = error_of(&text);
    assert!(
        msg.contains("automaton.edges[2].event") && msg.contains("deterministic"),
        "{msg}"
    );
}

#[test]
fn agent_counts_must_agree_between_sections() {
    let text = fig3_with("[[agents]]\nposition = [4.2, 2.0]\n", "");
    let msg = error_of(&text);
    assert!(
        msg.contains("coupling.matrices.J1") && msg.contains("3 agents"),
        "{msg}"
    );
    let text = fig3_with(
        "[formations.square]\npairs = [",
        "[formations.line]\noffsets = [[0.0, 0.0]]\n\n[formations.square]\npairs = [",
    );
    let msg = error_of(&text);
    assert!(
        msg.contains("formations.line.offsets") && msg.contains("4 agents"),
        "{msg}"
    );
}

#[test]
fn non_convex_polygons_are_refused() {
    let text = format!(
        "{FIG3}\n[[obstacles]]\nname = \"dart\"\nkind = \"polygon\"\nvertices = [[0.0, 0.0], [4.0, 0.0], [1.0, 1.0], [0.0, 4.0]]\n"
    );
    let msg = error_of(&text);
    assert!(
        msg.contains("obstacles[3]") && msg.to_lowercase().contains("convex"),
        "{msg}"
    );
}

#[test]
fn unknown_fields_are_refused_with_their_path() {
    let msg = error_of(&fig3_with("rho = 0.5", "rho = 0.5\nrhoo = 1.0"));
    assert!(msg.contains("avoidance") && msg.contains("rhoo"), "{msg}");
}

#[test]
fn bad_path_expressions_name_the_component() {
    let msg = error_of(&fig3_with("\"sin(0.25*t)\"", "\"sin(0.25*y)\""));
    assert!(
        msg.contains("paths.main.b[2]") && msg.contains("only variable allowed is t"),
        "{msg}"
    );
}

#[test]
fn unknown_formation_names_the_known_ones() {
    let msg = error_of(&fig3_with("initial = \"square\"", "initial = \"circle\""));
    assert!(
        msg.contains("automaton.initial") && msg.contains("\"square\""),
        "{msg}"
    );
}

#[test]
fn garbage_is_an_error_not_a_panic() {
    for text in ["", "not toml at all [[[", "name = 1", "\u{0}\u{1}"] {
        error_of(text);
    }
}

#[test]
fn names_and_labels_longer_than_a_frame_holds_are_refused() {
    let long = "s".repeat(65);
    let msg = error_of(&fig3_with(
        "[formations.square]",
        &format!("[formations.{long}]"),
    ));
    assert!(
        msg.contains(&format!("formations.{long}")) && msg.contains("1 to 64 bytes"),
        "{msg}"
    );
    let text = fig3_with(
        "initial = \"square\"",
        &format!("initial = \"square\"\nedges = [{{ from = \"square\", event = \"{long}\", to = \"square\" }}]"),
    );
    let msg = error_of(&text);
    assert!(
        msg.contains("automaton.edges[1].event") && msg.contains("(it is 65)"),
        "{msg}"
    );
    let ok = "e".repeat(64);
    let text = fig3_with(
        "initial = \"square\"",
        &format!("initial = \"square\"\nedges = [{{ from = \"square\", event = \"{ok}\", to = \"square\" }}]"),
    );
    Model::load(&text, "test.toml").unwrap();
}

/// paper-fig3 with obstacle 2 given `extra` lines after its position.
fn obstacle2_with(extra: &str) -> String {
    fig3_with(
        "position = [-0.82, 15.90]",
        &format!("position = [-0.82, 15.90]\n{extra}"),
    )
}

#[test]
fn waypoints_together_with_a_velocity_are_refused() {
    let msg = error_of(&obstacle2_with(
        "velocity = [1.0, 0.0]\nwaypoints = [[0.0, 0.0], [2.0, 0.0]]\nspeed = 1.0",
    ));
    assert!(
        msg.contains("field `obstacles[2].waypoints` = [[0.0, 0.0], [2.0, 0.0]]")
            && msg.contains("`velocity` = [1.0, 0.0]")
            && msg.contains("not both"),
        "{msg}"
    );
}

#[test]
fn a_speed_without_waypoints_is_refused() {
    let msg = error_of(&obstacle2_with("speed = 1.5"));
    assert!(
        msg.contains("field `obstacles[2].speed` = 1.5") && msg.contains("no `waypoints`"),
        "{msg}"
    );
    let msg = error_of(&obstacle2_with("velocity = [1.0, 0.0]\nspeed = 1.5"));
    assert!(
        msg.contains("field `obstacles[2].speed` = 1.5") && msg.contains("moves by `velocity`"),
        "{msg}"
    );
}

#[test]
fn fewer_than_two_waypoints_are_refused() {
    for (list, shown) in [("[]", "[]"), ("[[0.0, 0.0]]", "[[0.0, 0.0]]")] {
        let msg = error_of(&obstacle2_with(&format!("waypoints = {list}\nspeed = 1.0")));
        assert!(
            msg.contains(&format!("field `obstacles[2].waypoints` = {shown}"))
                && msg.contains("at least 2 waypoints"),
            "{msg}"
        );
    }
}

/// Absolute positions written as waypoints: the first is the point's position, not [0, 0].
#[test]
fn a_nonzero_first_waypoint_is_refused() {
    let msg = error_of(&obstacle2_with(
        "waypoints = [[-0.82, 15.9], [1.18, 15.9]]\nspeed = 1.0",
    ));
    assert!(
        msg.contains("field `obstacles[2].waypoints[1]` = [-0.82, 15.9]")
            && msg.contains("must be [0, 0]")
            && msg.contains("offsets")
            && msg.contains("this one is the point's `position`"),
        "{msg}"
    );
    let text = format!(
        "{FIG3}\n[[obstacles]]\nkind = \"polygon\"\nvertices = [[9.0, 0.0], [10.0, 0.0], [10.0, 1.0]]\nwaypoints = [[9.0, 0.0], [9.0, 5.0]]\nspeed = 1.0\n"
    );
    let msg = error_of(&text);
    assert!(
        msg.contains("field `obstacles[3].waypoints[1]` = [9.0, 0.0]")
            && msg.contains("its `vertices` place it"),
        "{msg}"
    );
}

/// A repeated waypoint would be a leg of length 0 — not a pause, which has no duration to
/// give — so it is refused.
#[test]
fn a_repeated_waypoint_is_refused() {
    let msg = error_of(&obstacle2_with(
        "waypoints = [[0.0, 0.0], [1.0, 0.0], [1.0, 0.0], [1.0, 2.0]]\nspeed = 1.0",
    ));
    assert!(
        msg.contains("field `obstacles[2].waypoints[3]` = [1.0, 0.0]")
            && msg.contains("repeats waypoints[2]")
            && msg.contains("does not stop"),
        "{msg}"
    );
}

/// A body has no `position` (its vertices place it); a shape field of another kind is
/// refused rather than ignored.
#[test]
fn a_position_on_a_body_is_refused() {
    let text = format!(
        "{FIG3}\n[[obstacles]]\nkind = \"polygon\"\nvertices = [[9.0, 0.0], [10.0, 0.0], [10.0, 1.0]]\nposition = [20.0, 20.0]\n"
    );
    let msg = error_of(&text);
    assert!(
        msg.contains("field `obstacles[3].position` = [20.0, 20.0]")
            && msg.contains("a `polygon` obstacle takes `vertices` and no `position`"),
        "{msg}"
    );
    let msg = error_of(&obstacle2_with("min = [0.0, 0.0]"));
    assert!(
        msg.contains("field `obstacles[2].min` = [0.0, 0.0]")
            && msg.contains("a `point` obstacle takes `position` and no `min`"),
        "{msg}"
    );
}

/// `obstacle<k>` is the k-th obstacle's default name (k from 1); another obstacle may not
/// take it, nor the 0-based `obstacle0`.
#[test]
fn a_default_name_on_another_obstacle_is_refused() {
    let msg = error_of(&fig3_with("name = \"obstacle1\"", "name = \"obstacle2\""));
    assert!(
        msg.contains("field `obstacles[1].name` = \"obstacle2\"")
            && msg.contains("counted from 1 (this one's is \"obstacle1\")"),
        "{msg}"
    );
    let msg = error_of(&fig3_with("name = \"obstacle1\"", "name = \"obstacle0\""));
    assert!(
        msg.contains("field `obstacles[1].name` = \"obstacle0\""),
        "{msg}"
    );
}

#[test]
fn duplicate_obstacle_names_name_the_first_holder() {
    let text = fig3_with("name = \"obstacle1\"", "name = \"post\"");
    let msg = error_of(&text.replacen("name = \"obstacle2\"", "name = \"post\"", 1));
    assert!(
        msg.contains("field `obstacles[2].name` = \"post\"")
            && msg.contains("obstacles[1] has this one"),
        "{msg}"
    );
}

#[test]
fn a_guard_on_a_missing_default_name_says_how_they_count() {
    let text = fig3_with(
        "initial = \"square\"",
        "initial = \"square\"\ntriggers = [{ event = \"e\", guard = { kind = \"near-obstacle\", obstacle = \"obstacle0\", distance = 1.0 } }]",
    );
    let msg = error_of(&text);
    assert!(
        msg.contains("automaton.triggers[1].guard.obstacle")
            && msg.contains("\"obstacle0\"")
            && msg.contains("counted from 1"),
        "{msg}"
    );
}
