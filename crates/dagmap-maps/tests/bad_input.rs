//! Bad input gets a typed error naming the file and the element, never a panic.

use dagmap_maps::*;

fn lanelet(id: i64, y: f64, extra: &str) -> String {
    format!(
        r#"<lanelet id="{id}">
  <leftBound><point><x>0</x><y>{l}</y></point><point><x>50</x><y>{l}</y></point><lineMarking>dashed</lineMarking></leftBound>
  <rightBound><point><x>0</x><y>{y}</y></point><point><x>50</x><y>{y}</y></point><lineMarking>solid</lineMarking></rightBound>
  {extra}
</lanelet>"#,
        l = y + 3.5
    )
}

fn doc(body: &str) -> String {
    format!(
        "<?xml version='1.0'?>\n<commonRoad commonRoadVersion=\"2020a\" benchmarkID=\"T-1\">\n{body}\n</commonRoad>\n"
    )
}

fn parse(text: &str) -> Result<CommonRoadMap> {
    CommonRoadMap::parse(text, "t.xml")
}

#[test]
fn a_valid_two_lane_road_assembles_into_three_boundaries() {
    let text = doc(&format!(
        "{}\n{}",
        lanelet(1, 0.0, r#"<adjacentLeft ref="2" drivingDir="same"/>"#),
        lanelet(2, 3.5, r#"<adjacentRight ref="1" drivingDir="same"/>"#)
    ));
    let map = parse(&text).expect("valid");
    let (g, stats) = map
        .to_lane_graph(&CommonRoadOptions::default(), "t.xml")
        .expect("graph");
    assert_eq!(g.to_boundaries().len(), 3, "{stats:?}");
    assert_eq!(stats.duplicates, 1);
    // The shared bound keeps a known marking.
    assert!(
        g.to_boundaries()
            .iter()
            .all(|b| b.marking != dagmap_graph::Marking::Unknown)
    );
}

#[test]
fn truncated_xml() {
    let text = doc(&lanelet(1, 0.0, ""));
    let cut = &text[..text.len() / 2];
    let e = parse(cut).expect_err("truncated");
    assert!(matches!(e, MapError::Xml { .. }), "{e}");
    assert!(e.to_string().starts_with("t.xml: XML error"), "{e}");
}

#[test]
fn dangling_reference_names_both_ids() {
    let e = parse(&doc(&lanelet(7, 0.0, r#"<successor ref="99"/>"#))).expect_err("dangling");
    let msg = e.to_string();
    assert!(matches!(e, MapError::DanglingReference { .. }));
    assert!(
        msg.contains("lanelet 7") && msg.contains("lanelet 99"),
        "{msg}"
    );
}

#[test]
fn nan_and_bad_numbers() {
    let text = doc(&lanelet(3, 0.0, "")).replacen("<x>50</x>", "<x>NaN</x>", 1);
    let e = parse(&text).expect_err("nan");
    let msg = e.to_string();
    assert!(
        msg.contains("lanelet 3 leftBound") && msg.contains("not finite") && msg.contains("line"),
        "{msg}"
    );
    let text = doc(&lanelet(3, 0.0, "")).replacen("<x>50</x>", "<x>fifty</x>", 1);
    assert!(
        parse(&text)
            .expect_err("text")
            .to_string()
            .contains("not a number")
    );
}

#[test]
fn zero_length_and_self_intersecting_bounds() {
    let zero = doc(&lanelet(4, 0.0, "")).replacen("<x>50</x><y>3.5</y>", "<x>0</x><y>3.5</y>", 1);
    let e = parse(&zero).expect_err("zero length");
    assert!(
        e.to_string().contains("lanelet 4 leftBound") && e.to_string().contains("at least 2"),
        "{e}"
    );
    let crossing = doc(&lanelet(5, 0.0, "").replacen(
        "<point><x>50</x><y>3.5</y></point>",
        "<point><x>50</x><y>3.5</y></point><point><x>25</x><y>10</y></point><point><x>25</x><y>-5</y></point>",
        1,
    ));
    let e = parse(&crossing).expect_err("crossing");
    assert!(e.to_string().contains("crosses itself"), "{e}");
}

#[test]
fn successor_cycle() {
    let text = doc(&format!(
        "{}\n{}",
        lanelet(1, 0.0, r#"<successor ref="2"/>"#),
        lanelet(2, 0.0, r#"<successor ref="1"/>"#)
    ));
    let e = parse(&text).expect_err("cycle");
    assert!(matches!(e, MapError::SuccessorCycle { .. }), "{e}");
}

#[test]
fn missing_bound_duplicate_id_wrong_root() {
    let e = parse(&doc(r#"<lanelet id="1"><leftBound/></lanelet>"#)).expect_err("no bound");
    assert!(e.to_string().contains("lanelet 1"), "{e}");
    let two = doc(&format!("{}\n{}", lanelet(1, 0.0, ""), lanelet(1, 7.0, "")));
    assert!(
        parse(&two)
            .expect_err("dup")
            .to_string()
            .contains("duplicate id")
    );
    assert!(
        parse("<osm/>")
            .expect_err("root")
            .to_string()
            .contains("expected <commonRoad>")
    );
}

#[test]
fn bad_argoverse_json() {
    let e = Av2Map::parse("{\"lane_segments\": {", "m.json").expect_err("truncated");
    assert!(matches!(e, MapError::Json { .. }), "{e}");
    let one_point = r#"{"lane_segments": {"5": {"id": 5, "left_lane_boundary": [{"x": 0, "y": 0, "z": 0}],
        "right_lane_boundary": [{"x": 0, "y": 1, "z": 0}, {"x": 5, "y": 1, "z": 0}]}}}"#;
    let e = Av2Map::parse(one_point, "m.json").expect_err("one point");
    assert!(
        e.to_string().contains("lane segment 5") && e.to_string().contains("left_lane_boundary"),
        "{e}"
    );
}
