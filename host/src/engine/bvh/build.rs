//! Provides the build of the structure: obvhs's BVH2 over the scene's triangles with its boxes
//! padded against rounding, collapsed into BVH8 nodes (`collapse.rs`) and moved to 2 MB pages
//! (`memory.rs`).

use glam::{Vec3, Vec3A};
use obvhs::{
    bvh2::{builder::build_bvh2_from_tris, Bvh2},
    triangle::Triangle,
    BvhBuildParams,
};

use super::memory::{huge_pages, PREFETCH_ABOVE};
use super::{Accel, Node8, SimdLevel, Tri4};

/// obvhs's build for scenes that fit in the L2 cache (at most [`SMALL_SCENE_TRIS`]
/// triangles), with one triangle per BVH2 leaf: the collapse to BVH8 groups triangles into
/// leaf blocks itself (see `collapse`). obvhs's own leaves (up to eight triangles, merged by a
/// cost model of scalar BVH2 traversal) can join triangles far apart: in the Cornell box one
/// leaf held the right wall and a face of the tall block, so its box filled half the room
/// (2.4 blocks per ray; with leaves of one triangle, rays there run 1.2x-1.3x faster). On
/// the dragon (871k triangles) the finer tree is deeper and larger, and primary closest hits
/// ran ~12% slower, so larger scenes keep obvhs's leaves ([`BVH2_PARAMS`]). With the
/// least-cost collapse (`collapse::collapse_costs`) they still ran ~7% slower (0.99x against
/// 1.06x Embree, five alternating runs), incoherent rays no faster.
pub(super) const BVH2_PARAMS_SMALL: BvhBuildParams = BvhBuildParams {
    max_prims_per_leaf: 1,
    ..BvhBuildParams::medium_build()
};

/// obvhs's build for scenes larger than [`SMALL_SCENE_TRIS`].
pub(super) const BVH2_PARAMS: BvhBuildParams = BvhBuildParams::medium_build();

/// Scenes up to this many triangles (about 1 MB of nodes and blocks, as [`PREFETCH_ABOVE`])
/// build with [`BVH2_PARAMS_SMALL`].
const SMALL_SCENE_TRIS: usize = 16_384;

/// obvhs's BVH2 over `triangles`.
pub(super) fn bvh2(triangles: &[[Vec3; 3]], params: BvhBuildParams) -> Bvh2 {
    let tris: Vec<Triangle> = triangles
        .iter()
        .map(|t| Triangle {
            v0: t[0].into(),
            v1: t[1].into(),
            v2: t[2].into(),
        })
        .collect();
    let mut build_time = std::time::Duration::ZERO;
    build_bvh2_from_tris(&tris, params, &mut build_time)
}

impl Accel {
    /// Builds the BVH over `triangles` (which must be finite and non-degenerate).
    pub fn build(triangles: &[[Vec3; 3]]) -> Self {
        Self::build_with(triangles, SimdLevel::detect())
    }

    /// [`Accel::build`] with the traversal running on `level` (which the CPU must support;
    /// tests compare the levels).
    pub fn build_with(triangles: &[[Vec3; 3]], level: SimdLevel) -> Self {
        let level = if level == SimdLevel::Avx2 && SimdLevel::detect() != SimdLevel::Avx2 {
            SimdLevel::detect()
        } else {
            level
        };
        let mut accel = Accel {
            nodes: Vec::new(),
            blocks: Vec::new(),
            triangles: triangles.len(),
            stack_need: 1,
            level,
            prefetch: false,
        };
        if triangles.is_empty() {
            return accel;
        }
        let params = if triangles.len() <= SMALL_SCENE_TRIS {
            BVH2_PARAMS_SMALL
        } else {
            BVH2_PARAMS
        };
        let mut bvh = bvh2(triangles, params);
        // The slab test is exact up to rounding, so a ray through a vertex or an edge lying on
        // a node's boundary could be rejected by rounding. Padding every box by a little more
        // than the rounding error makes traversal conservative (cf. Ize, "Robust BVH Ray
        // Traversal").
        for node in &mut bvh.nodes {
            let (lo, hi) = (node.aabb.min, node.aabb.max);
            let pad = (hi - lo).max_element() * 1e-5 + lo.abs().max(hi.abs()).max_element() * 1e-6;
            node.aabb.min -= Vec3A::splat(pad);
            node.aabb.max += Vec3A::splat(pad);
        }
        accel.collapse(&bvh, triangles);
        accel.nodes = huge_pages(std::mem::take(&mut accel.nodes));
        accel.blocks = huge_pages(std::mem::take(&mut accel.blocks));
        let bytes = accel.nodes.len() * std::mem::size_of::<Node8>()
            + accel.blocks.len() * std::mem::size_of::<Tri4>();
        accel.prefetch = bytes > PREFETCH_ABOVE;
        accel
    }
}
