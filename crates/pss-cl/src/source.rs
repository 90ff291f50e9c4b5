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
];

/// The whole program: every file of `kernels-cl/` in dependency order.
pub fn program_source() -> String {
    let mut s = String::new();
    for (name, text) in FILES {
        s.push_str(&format!("#line 1 \"kernels-cl/{name}\"\n"));
        s.push_str(text);
        s.push('\n');
    }
    s
}
