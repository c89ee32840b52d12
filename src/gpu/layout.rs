//! The contract between the host and the WGSL kernels: `#[repr(C)]` Pod mirrors of the structs
//! in `shaders/solver_common.wgsl`, the shared constants, and each kernel's bindings by name.
//! The tests read the shaders with naga (the compiler inside wgpu) and compare sizes, field
//! offsets, constant values and binding names with these (WGSL: vec3<f32> has alignment 16 and
//! size 12, so a scalar after it packs into the fourth lane).

use bytemuck::{Pod, Zeroable};

use crate::optim::cpu;
use crate::optim::loss::{self, partial};

/// Per-level constants (uniform).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub struct LevelParams {
    pub n: u32,
    pub k: u32,
    pub width: u32,
    pub height: u32,
    pub alpha: f32,
    pub planar_scale: f32,
    pub data_scale: f32,
    pub w_depth: f32,
    pub w_normal: f32,
    pub w_planar: f32,
    pub min_depth: f32,
    pub max_depth: f32,
    pub beta1: f32,
    pub beta2: f32,
    pub adam_eps: f32,
    pub inv_n: f32,
    pub coarse_width: u32,
    pub coarse_height: u32,
    pub groups: u32,
    /// 1 when the upsampling carries the coarse level's correction (faces without model
    /// normals, `optim::cpu::upsample`), 0 when it carries its depth.
    pub upsample_correction: u32,
}

/// One iteration's step: rates and Adam bias corrections (storage array, one per iteration).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub struct Step {
    pub lr_depth: f32,
    pub lr_normal: f32,
    pub lr_scale: f32,
    pub c1: f32,
    pub c2: f32,
    pub update: u32,
    pub _pad0: u32,
    pub _pad1: u32,
}

/// What never changes for a pixel during a level.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub struct PixelStatic {
    pub dir: [f32; 3],
    pub depth_bar: f32,
    pub normal_bar: [f32; 3],
    pub confidence: f32,
    pub face: u32,
    pub rev_start: u32,
    pub rev_end: u32,
    pub _pad: u32,
}

/// Slots of the `state` buffer (λ, gauge, Adam moments of λ, iteration counter).
pub mod state {
    pub const SCALE: usize = 0;
    pub const GAUGE: usize = 6;
    pub const M: usize = 8;
    pub const V: usize = 14;
    pub const ITER: usize = 20;
    /// Length in f32 (padded).
    pub const LEN: usize = 32;
}

/// Partial sums per workgroup, in the CPU's slot order ([`crate::optim::loss::partial`]).
pub const PARTIALS: usize = partial::LEN;
/// Invocations per workgroup of every kernel.
pub const WORKGROUP: u32 = 256;

/// Every `const` of the WGSL sources with its Rust value: the one table that ties the two
/// (checked against naga's evaluation of the shaders in the tests below).
pub const WGSL_CONSTANTS: [(&str, f64); 17] = [
    ("WG", WORKGROUP as f64),
    ("S_SCALE", state::SCALE as f64),
    ("S_GAUGE", state::GAUGE as f64),
    ("S_M", state::M as f64),
    ("S_V", state::V as f64),
    ("S_ITER", state::ITER as f64),
    ("PARTIALS", PARTIALS as f64),
    ("P_PLANAR", partial::PLANAR as f64),
    ("P_DEPTH", partial::DEPTH as f64),
    ("P_NORMAL", partial::NORMAL as f64),
    ("P_SCALE", partial::SCALE as f64),
    ("GATHER_SLOTS", (partial::LEN - partial::DEPTH) as f64),
    ("EPS_PLANE", loss::EPS_PLANE as f64),
    ("EPS_NORMAL", loss::EPS_NORMAL as f64),
    ("EPS_LENGTH", loss::EPS_LENGTH as f64),
    ("MIN_SCALE", cpu::MIN_SCALE as f64),
    ("UPSAMPLE_SIGMA_LOG", cpu::UPSAMPLE_SIGMA_LOG as f64),
];

/// The shared declarations every kernel is compiled with (prepended to its body).
pub const COMMON: &str = include_str!("../../shaders/solver_common.wgsl");

/// The solver's kernels.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kernel {
    /// λ·D̄ and n̄ on the coarsest level.
    Init,
    /// The edge-aware ×2 upsampling from the previous level.
    Upsample,
    /// n̂ and P per pixel.
    Geometry,
    /// Pass 1: a pixel's own plane terms and the edge factors.
    PlaneTerms,
    /// Pass 2: the terms that land on neighbours, the data terms and their partial sums.
    Gather,
    /// Adam on the pixels.
    Adam,
    /// Reduction, loss log, Adam on λ, the gauge.
    Finish,
}

/// A kernel's file and its bindings (group 0), in binding order: the host binds buffers by
/// these names, and a test checks them against the WGSL's `@binding(i) var … name`.
pub struct KernelDef {
    /// The kernel.
    pub kernel: Kernel,
    /// File stem in shaders/.
    pub name: &'static str,
    /// The body (without [`COMMON`]).
    pub body: &'static str,
    /// Binding names, binding i = entry i.
    pub bindings: &'static [&'static str],
}

/// Every kernel, in [`Kernel`] order.
pub const KERNELS: [KernelDef; 7] = [
    KernelDef {
        kernel: Kernel::Init,
        name: "solver_init",
        body: include_str!("../../shaders/solver_init.wgsl"),
        bindings: &["lp", "pix", "vars", "state"],
    },
    KernelDef {
        kernel: Kernel::Upsample,
        name: "solver_upsample",
        body: include_str!("../../shaders/solver_upsample.wgsl"),
        bindings: &["lp", "pix", "coarse", "coarse_pix", "vars", "state"],
    },
    KernelDef {
        kernel: Kernel::Geometry,
        name: "solver_geometry",
        body: include_str!("../../shaders/solver_geometry.wgsl"),
        bindings: &["lp", "pix", "vars", "geo"],
    },
    KernelDef {
        kernel: Kernel::PlaneTerms,
        name: "solver_plane_terms",
        body: include_str!("../../shaders/solver_plane_terms.wgsl"),
        bindings: &["lp", "pix", "geo", "edges", "factors", "grads", "partials"],
    },
    KernelDef {
        kernel: Kernel::Gather,
        name: "solver_gather",
        body: include_str!("../../shaders/solver_gather.wgsl"),
        bindings: &["lp", "pix", "geo", "factors", "rev_edge", "grads", "partials", "state"],
    },
    KernelDef {
        kernel: Kernel::Adam,
        name: "solver_adam",
        body: include_str!("../../shaders/solver_adam.wgsl"),
        bindings: &["lp", "grads", "vars", "moments", "steps", "state"],
    },
    KernelDef {
        kernel: Kernel::Finish,
        name: "solver_finish",
        body: include_str!("../../shaders/solver_finish.wgsl"),
        bindings: &["lp", "partials", "state", "steps", "loss_log"],
    },
];

impl Kernel {
    /// The kernel's definition.
    pub fn def(self) -> &'static KernelDef {
        &KERNELS[self as usize]
    }

    /// The full WGSL source, as the device compiles it.
    pub fn source(self) -> String {
        format!("{COMMON}\n{}", self.def().body)
    }
}

#[cfg(all(test, not(target_arch = "wasm32")))]
mod tests {
    use super::*;

    /// The module naga makes of a kernel (the compiler inside wgpu), validated.
    fn module_of(def: &KernelDef) -> (naga::Module, naga::valid::ModuleInfo) {
        let source = def.kernel.source();
        let module = naga::front::wgsl::parse_str(&source)
            .unwrap_or_else(|e| panic!("{}.wgsl does not parse:\n{}", def.name, e.emit_to_string(&source)));
        let info = naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::empty())
            .validate(&module)
            .unwrap_or_else(|e| panic!("{}.wgsl does not validate:\n{}", def.name, e.emit_to_string(&source)));
        (module, info)
    }

    /// (size, [(member, offset)]) of a WGSL struct, by naga's layouter (WGSL's layout rules).
    fn wgsl_struct(module: &naga::Module, name: &str) -> (u32, Vec<(String, u32)>) {
        let mut layouter = naga::proc::Layouter::default();
        layouter.update(module.to_ctx()).expect("layout");
        let (handle, ty) = module
            .types
            .iter()
            .find(|(_, t)| t.name.as_deref() == Some(name))
            .unwrap_or_else(|| panic!("no struct {name} in solver_common.wgsl"));
        let naga::TypeInner::Struct { members, span } = &ty.inner else { panic!("{name} is not a struct") };
        assert_eq!(layouter[handle].size, *span);
        (*span, members.iter().map(|m| (m.name.clone().unwrap_or_default(), m.offset)).collect())
    }

    macro_rules! rust_fields {
        ($t:ty: $($f:ident),+ $(,)?) => {
            (std::mem::size_of::<$t>() as u32, vec![$((stringify!($f).to_string(), std::mem::offset_of!($t, $f) as u32)),+])
        };
    }

    #[test]
    fn rust_structs_have_the_wgsl_layout() {
        let (module, _) = module_of(Kernel::Init.def());
        let rust = [
            (
                "LevelParams",
                rust_fields!(LevelParams: n, k, width, height, alpha, planar_scale, data_scale, w_depth, w_normal,
                    w_planar, min_depth, max_depth, beta1, beta2, adam_eps, inv_n, coarse_width, coarse_height,
                    groups, upsample_correction),
            ),
            ("Step", rust_fields!(Step: lr_depth, lr_normal, lr_scale, c1, c2, update, _pad0, _pad1)),
            (
                "PixelStatic",
                rust_fields!(PixelStatic: dir, depth_bar, normal_bar, confidence, face, rev_start, rev_end, _pad),
            ),
        ];
        for (name, expected) in rust {
            assert_eq!(wgsl_struct(&module, name), expected, "{name}: (size, fields) differ between Rust and WGSL");
        }
    }

    /// A WGSL constant's value, from naga's constant evaluation.
    fn constant_value(module: &naga::Module, c: &naga::Constant) -> f64 {
        match module.global_expressions[c.init] {
            naga::Expression::Literal(naga::Literal::U32(v)) => v as f64,
            naga::Expression::Literal(naga::Literal::I32(v)) => v as f64,
            naga::Expression::Literal(naga::Literal::F32(v)) => v as f64,
            ref e => panic!("constant {:?} is not a scalar literal: {e:?}", c.name),
        }
    }

    #[test]
    fn every_wgsl_constant_has_its_rust_value() {
        for def in &KERNELS {
            let (module, _) = module_of(def);
            for (_, c) in module.constants.iter() {
                let name = c.name.as_deref().unwrap_or("?");
                let Some(&(_, rust)) = WGSL_CONSTANTS.iter().find(|(n, _)| *n == name) else {
                    panic!("{}: const {name} is not in layout::WGSL_CONSTANTS", def.name)
                };
                let wgsl = constant_value(&module, c);
                // f32 literals compare at f32 precision.
                assert!(
                    (wgsl - rust).abs() <= 1e-7 * rust.abs(),
                    "{}: {name} = {wgsl} in WGSL, {rust} in Rust",
                    def.name
                );
            }
        }
        let modules: Vec<naga::Module> = KERNELS.iter().map(|d| module_of(d).0).collect();
        for (name, _) in WGSL_CONSTANTS {
            let used = modules.iter().any(|m| m.constants.iter().any(|(_, c)| c.name.as_deref() == Some(name)));
            assert!(used, "{name} is in WGSL_CONSTANTS but in no shader");
        }
    }

    #[test]
    fn bindings_are_named_as_the_host_binds_them() {
        for (i, def) in KERNELS.iter().enumerate() {
            assert_eq!(def.kernel as usize, i, "KERNELS is not in Kernel order");
            let (module, _) = module_of(def);
            let mut found: Vec<(u32, String)> = module
                .global_variables
                .iter()
                .filter_map(|(_, g)| g.binding.as_ref().map(|b| (b.binding, g.name.clone().unwrap_or_default())))
                .collect();
            found.sort();
            let expected: Vec<(u32, String)> =
                def.bindings.iter().enumerate().map(|(b, n)| (b as u32, n.to_string())).collect();
            assert_eq!(found, expected, "{}: bindings", def.name);
            assert!(module.entry_points.iter().any(|e| e.name == "main" && e.workgroup_size[0] == WORKGROUP));
        }
        // Every shader file in shaders/ is a kernel or the common part (none forgotten).
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("shaders");
        for entry in std::fs::read_dir(dir).unwrap() {
            let name = entry.unwrap().file_name().to_string_lossy().into_owned();
            if let Some(stem) = name.strip_suffix(".wgsl") {
                assert!(stem == "solver_common" || KERNELS.iter().any(|k| k.name == stem), "{name} is not used");
            }
        }
    }

    /// The kernels' storage buffers stay within WebGPU's default 8 per stage.
    #[test]
    fn kernels_fit_the_default_binding_limits() {
        for def in &KERNELS {
            let (module, _) = module_of(def);
            let storage = module
                .global_variables
                .iter()
                .filter(|(_, g)| matches!(g.space, naga::AddressSpace::Storage { .. }))
                .count();
            assert!(storage <= 8, "{} binds {storage} storage buffers", def.name);
        }
    }
}
