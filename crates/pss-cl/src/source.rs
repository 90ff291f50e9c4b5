//! The kernel sources, embedded at compile time and flattened into one
//! program with `#line` markers so compiler messages name the real file.

const FILES: &[(&str, &str)] = &[
    (
        "common/types.h",
        include_str!("../../../kernels-cl/common/types.h"),
    ),
    (
        "common/pss_math.h",
        include_str!("../../../kernels-cl/common/pss_math.h"),
    ),
    (
        "predictor.cl",
        include_str!("../../../kernels-cl/predictor.cl"),
    ),
    (
        "corrector.cl",
        include_str!("../../../kernels-cl/corrector.cl"),
    ),
    ("refine.cl", include_str!("../../../kernels-cl/refine.cl")),
    ("project.cl", include_str!("../../../kernels-cl/project.cl")),
    ("render.cl", include_str!("../../../kernels-cl/render.cl")),
    ("raycast.cl", include_str!("../../../kernels-cl/raycast.cl")),
    ("grid.cl", include_str!("../../../kernels-cl/grid.cl")),
    ("layout.cl", include_str!("../../../kernels-cl/layout.cl")),
    ("peak.cl", include_str!("../../../kernels-cl/peak.cl")),
    // after the files whose functions it probes
    (
        "math_probe.cl",
        include_str!("../../../kernels-cl/math_probe.cl"),
    ),
];

/// The constants that the kernels and their CPU twins share, written once in
/// Rust and `#define`d for the kernels at the head of the program (no file
/// of `kernels-cl/` defines them: `tests/parity.rs` checks).
pub fn shared_constants() -> Vec<(&'static str, String)> {
    use pss_core::cpu;
    let f = |x: f32| format!("{x:e}f");
    let mut v = vec![
        ("LANES", pss_core::grid::LANES.to_string()),
        ("INV_POWER_STEPS", cpu::common::INV_POWER_STEPS.to_string()),
        ("CAND_BY", pss_core::candidates::BY.to_string()),
        ("CAND_BZ", pss_core::candidates::BZ.to_string()),
        ("MAX_NB", cpu::common::MAX_NB.to_string()),
        ("DBRENT_ITMAX", cpu::corrector::DBRENT_ITMAX.to_string()),
        ("REFINE_TERMS", cpu::refine::REFINE_TERMS.to_string()),
        ("REFINE_PACKED", cpu::refine::REFINE_PACKED.to_string()),
        ("REFINE3_TERMS", cpu::refine::REFINE3_TERMS.to_string()),
        ("REFINE3_PACKED", cpu::refine::REFINE3_PACKED.to_string()),
        ("REFINE_CUBIC_PIVOT", f(cpu::refine::REFINE_CUBIC_PIVOT)),
        ("REFINE_CUBIC_SPAN", f(cpu::refine::REFINE_CUBIC_SPAN)),
        ("EDGE_TERMS", cpu::refine::EDGE_TERMS.to_string()),
        ("EDGE_PACKED", cpu::refine::EDGE_PACKED.to_string()),
        ("EDGE_PASSES", cpu::refine::EDGE_PASSES.to_string()),
        ("EDGE_NORMAL", f(cpu::refine::EDGE_NORMAL)),
        ("EDGE_QMAX", f(cpu::refine::EDGE_QMAX)),
        ("EDGE_YMAX", f(cpu::refine::EDGE_YMAX)),
        ("EDGE_MIN", cpu::refine::EDGE_MIN.to_string()),
        ("EDGE_MAX", cpu::refine::EDGE_MAX.to_string()),
        ("EDGE_SHARP", f(cpu::refine::EDGE_SHARP)),
        ("EDGE_WMIN", f(cpu::refine::EDGE_WMIN)),
        ("EDGE_BEND", f(cpu::refine::EDGE_BEND)),
        ("EDGE_MOVE", f(cpu::refine::EDGE_MOVE)),
        ("EDGE_RECENTRE", f(cpu::refine::EDGE_RECENTRE)),
        ("EDGE_HT_MIN", f(cpu::refine::EDGE_HT_MIN)),
        ("RAYCAST_REFINE", cpu::raycast::RAYCAST_REFINE.to_string()),
        ("RAYCAST_CYCLE", f(cpu::raycast::RAYCAST_CYCLE)),
        (
            "RAYCAST_MAX_STEPS",
            cpu::raycast::RAYCAST_MAX_STEPS.to_string(),
        ),
        ("AMBIENT", f(cpu::render::AMBIENT)),
        ("HEADLIGHT", f(cpu::render::HEADLIGHT)),
        ("PEAK_CHAINS", cpu::peak::PEAK_CHAINS.to_string()),
        ("EXP_NEG_LOG2E", f(cpu::common::EXP_NEG_LOG2E)),
        ("MATH_PROBE_IN", cpu::math_probe::MATH_PROBE_IN.to_string()),
        (
            "MATH_PROBE_OUT",
            cpu::math_probe::MATH_PROBE_OUT.to_string(),
        ),
    ];
    let names = [
        "EXP_NEG_P1",
        "EXP_NEG_P2",
        "EXP_NEG_P3",
        "EXP_NEG_P4",
        "EXP_NEG_P5",
        "EXP_NEG_P6",
    ];
    for (name, p) in names.into_iter().zip(cpu::common::EXP_NEG_POLY) {
        v.push((name, f(p)));
    }
    v
}

/// `PSS_COMPACT[m]`, for each mask `m` of the LANES = 8 lanes of a step:
/// nibble `o` holds the lane of the `o`-th set bit of `m` (the lanes past
/// the set bits keep their own index). `gather_next` moves a step's
/// neighbours to the front of its vectors with it (one `shuffle` per
/// coordinate, then one store of the whole vector) in place of a store per
/// lane.
pub fn lane_compaction_table() -> String {
    assert_eq!(pss_core::grid::LANES, 8, "PSS_COMPACT holds 8 lanes");
    let codes: Vec<String> = (0u32..256)
        .map(|m| {
            let set: Vec<u32> = (0..8).filter(|l| m >> l & 1 == 1).collect();
            let code = (0..8u32).fold(0u32, |c, o| {
                c | set.get(o as usize).copied().unwrap_or(o) << (4 * o)
            });
            format!("0x{code:08x}u")
        })
        .collect();
    format!(
        "__constant uint PSS_COMPACT[256] = {{{}}};\n",
        codes.join(",")
    )
}

/// The kernels' source files, by name (relative to `kernels-cl/`).
pub fn files() -> &'static [(&'static str, &'static str)] {
    FILES
}

/// The whole program: the shared constants, then every file of
/// `kernels-cl/` in dependency order.
pub fn program_source() -> String {
    let mut s = String::from("#line 1 \"shared constants (pss_cl::source::shared_constants)\"\n");
    for (name, value) in shared_constants() {
        s.push_str(&format!("#define {name} {value}\n"));
    }
    s.push_str(&lane_compaction_table());
    for (name, text) in FILES {
        s.push_str(&format!("#line 1 \"kernels-cl/{name}\"\n"));
        s.push_str(text);
        s.push('\n');
    }
    s
}
