//! Layout drawings: a ring's closing connector goes around the loops in
//! between, and titles fit on the canvas of a small plant.

use mhs_des::model::plant::Plant;
use mhs_des::render::draw::layout_svg;
use std::path::Path;

fn width(svg: &str) -> f64 {
    let at = svg.find("<svg ").unwrap();
    let w = &svg[at..];
    let w = &w[w.find("width=\"").unwrap() + 7..];
    w[..w.find('"').unwrap()].parse().unwrap()
}

#[test]
fn ring_connectors_go_around_the_loops() {
    let ring =
        Plant::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("layouts/ring4.ron")).unwrap();
    let svg = layout_svg(&ring, None);
    // Three connectors join neighbours (curves); the closing one, L4 -> L1,
    // is routed along a lane below the loops.
    assert_eq!(svg.matches("stroke=\"#7b3294\"").count(), 4);
    let routed: Vec<&str> = svg
        .lines()
        .filter(|l| l.starts_with("<polyline") && l.contains("#7b3294"))
        .collect();
    assert_eq!(routed.len(), 1, "{routed:?}");
    let pts: Vec<(f64, f64)> = routed[0]
        .split('"')
        .nth(1)
        .unwrap()
        .split(' ')
        .map(|p| {
            let (x, y) = p.split_once(',').unwrap();
            (x.parse().unwrap(), y.parse().unwrap())
        })
        .collect();
    // Its long horizontal run lies below every loop.
    let lane = pts.iter().map(|p| p.1).fold(f64::MIN, f64::max);
    // (the loops reach down to y = 470.6 on this canvas).
    assert!(lane > 480.0, "lane at {lane}");
    assert!(svg.contains("on another loop"), "subtitle");
    assert!(!svg.contains("on the next loop"));
}

#[test]
fn titles_fit_on_small_plants() {
    let svg = layout_svg(&Plant::tiny(), None);
    let title =
        "Layout tiny: 1 loops, 1 incoming, 2 storage, 1 outgoing points, 0 connectors; 8 pallets";
    assert!(svg.contains(title));
    // 17 px bold: at least 0.55 em per character, from x = 14.
    assert!(
        width(&svg) >= 14.0 + title.len() as f64 * 17.0 * 0.55,
        "width {}",
        width(&svg)
    );
    // The background covers the widened canvas.
    assert!(svg.contains(&format!("<rect x=\"0\" y=\"0\" width=\"{}\"", width(&svg))));
}
