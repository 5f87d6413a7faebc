//! Provides the collapse of obvhs's BVH2 into BVH8 nodes by the least surface-area cost
//! (Ylitie, Karras, Laine, HPG 2017): the least cost of every subtree in one to eight slots
//! ([`collapse_costs`]) and the build that follows those choices from the root
//! (`Accel::collapse`).

use glam::Vec3;
use obvhs::bvh2::Bvh2;

#[cfg(test)]
use super::EMPTY;
use super::{Accel, Node8, Tri4, COUNT_SHIFT, LEAF, LEAF_TRIS, MAX_LEAF_BLOCKS, WIDTH};

/// Cost of a leaf visit in [`collapse_costs`], in node visits: popping it and reading its
/// reference (a node visit, the unit, is a test of eight boxes and the pushes of the children
/// hit, about 76 instructions on the dragon; a leaf visit about 25 before its blocks).
const COST_LEAF: f32 = 0.3;
/// Cost of a triangle block's test in node visits (about 60 instructions: most blocks are
/// missed by every lane before the division). Of 0.5, 0.7, 0.85, 1.0 and 1.5, 0.7 traced the
/// dragon's incoherent rays fastest (`tessera bench rays`, five alternating runs), the others
/// within a few percent.
const COST_BLOCK: f32 = 0.7;
/// Most triangles [`collapse_costs`] puts in a leaf made of a BVH2 subtree (two blocks).
const COLLAPSE_LEAF_TRIS: u32 = 8;

/// How [`collapse_costs`] hangs a BVH2 subtree from a BVH8 node in at most j slots.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Choice {
    /// One slot: a leaf holding the subtree's triangles.
    Leaf,
    /// One slot: a BVH8 node whose children split eight slots over the subtree.
    Node,
    /// The left child in at most this many slots, the right child in the others.
    Split(u8),
}

/// The least surface-area costs of the collapse ([`Accel::collapse`]) per BVH2 node.
struct CollapseCosts {
    /// `cost[n][j - 1]`: the least cost of subtree n in at most j slots: over the slots and
    /// every node below them, surface area times cost per visit (1 per node, [`COST_LEAF`]
    /// plus [`COST_BLOCK`] per block for a leaf).
    cost: Vec<[f32; WIDTH]>,
    /// The choice that reaches `cost`.
    choice: Vec<[Choice; WIDTH]>,
}

impl CollapseCosts {
    /// The BVH2 subtrees that become the slots of the BVH8 node made of inner node `n`.
    fn node_slots(&self, b2: &[obvhs::bvh2::node::Bvh2Node], n: usize, out: &mut Vec<usize>) {
        let l = b2[n].first_index as usize;
        let k = self.node_split(l);
        self.slots(b2, l, k, out);
        self.slots(b2, l + 1, WIDTH - k, out);
    }

    /// How many of a node's eight slots go to its left child `l` (the right child is l + 1).
    fn node_split(&self, l: usize) -> usize {
        (1..WIDTH)
            .min_by(|&a, &b| {
                let c = |k: usize| self.cost[l][k - 1] + self.cost[l + 1][WIDTH - k - 1];
                c(a).total_cmp(&c(b))
            })
            .unwrap_or(1)
    }

    /// The slots of subtree `n` given at most `j`.
    fn slots(&self, b2: &[obvhs::bvh2::node::Bvh2Node], n: usize, j: usize, out: &mut Vec<usize>) {
        match self.choice[n][j - 1] {
            Choice::Split(k) => {
                let l = b2[n].first_index as usize;
                self.slots(b2, l, k as usize, out);
                self.slots(b2, l + 1, j - k as usize, out);
            }
            Choice::Leaf | Choice::Node => out.push(n),
        }
    }
}

/// The costs of [`CollapseCosts`], children before parents. A subtree in one slot is a leaf
/// (a BVH2 leaf, or at most [`COLLAPSE_LEAF_TRIS`] triangles: its area times [`COST_LEAF`]
/// plus its blocks times [`COST_BLOCK`]) or a node (its area, plus its children's least cost
/// in eight slots), whichever costs less; in j > 1 slots it may also split them between its
/// children.
fn collapse_costs(bvh: &Bvh2) -> CollapseCosts {
    let b2 = &bvh.nodes;
    // That children come after their parent in obvhs's order is not guaranteed, so the costs
    // follow an explicit post-order.
    let mut order = Vec::with_capacity(b2.len());
    let mut todo = vec![0usize];
    while let Some(n) = todo.pop() {
        order.push(n);
        if b2[n].prim_count == 0 {
            let f = b2[n].first_index as usize;
            todo.extend([f, f + 1]);
        }
    }
    let area = |n: usize| {
        let e = b2[n].aabb.max - b2[n].aabb.min;
        e.x * e.y + e.y * e.z + e.z * e.x
    };
    let mut count = vec![0u32; b2.len()];
    let mut c = CollapseCosts {
        cost: vec![[0.0; WIDTH]; b2.len()],
        choice: vec![[Choice::Leaf; WIDTH]; b2.len()],
    };
    for &n in order.iter().rev() {
        let f = b2[n].first_index as usize;
        count[n] = if b2[n].prim_count > 0 {
            b2[n].prim_count
        } else {
            count[f] + count[f + 1]
        };
        let a = area(n);
        let leaf = a * (COST_LEAF + count[n].div_ceil(LEAF_TRIS) as f32 * COST_BLOCK);
        if b2[n].prim_count > 0 {
            c.cost[n] = [leaf; WIDTH];
            continue;
        }
        let split = |c: &CollapseCosts, j: usize| {
            (1..j)
                .map(|k| (c.cost[f][k - 1] + c.cost[f + 1][j - k - 1], k))
                .min_by(|a, b| a.0.total_cmp(&b.0))
                .unwrap_or((f32::INFINITY, 1))
        };
        let node = a + split(&c, WIDTH).0;
        let (mut cost, mut choice) = if count[n] <= COLLAPSE_LEAF_TRIS && leaf <= node {
            (leaf, Choice::Leaf)
        } else {
            (node, Choice::Node)
        };
        c.cost[n][0] = cost;
        c.choice[n][0] = choice;
        for j in 2..=WIDTH {
            let (s, k) = split(&c, j);
            if s < cost {
                (cost, choice) = (s, Choice::Split(k as u8));
            }
            c.cost[n][j - 1] = cost;
            c.choice[n][j - 1] = choice;
        }
    }
    c
}

impl Accel {
    /// Collapses the BVH2 into BVH8 nodes by the least surface-area cost (Ylitie, Karras,
    /// Laine, "Efficient Incoherent Ray Traversal on GPUs Through Compressed Wide BVHs", HPG
    /// 2017): [`collapse_costs`] finds, for every BVH2 subtree, the cheapest way to hang it
    /// from a node as at most j slots (j = 1..8), each slot a leaf or a BVH8 node of its own;
    /// the build then follows those choices from the root.
    pub(super) fn collapse(&mut self, bvh: &Bvh2, triangles: &[[Vec3; 3]]) {
        let b2 = &bvh.nodes;
        let costs = collapse_costs(bvh);
        // Scene triangles of a subtree, in leaf order.
        let gather = |n: usize, out: &mut Vec<u32>| {
            let mut todo = vec![n];
            while let Some(n) = todo.pop() {
                let f = b2[n].first_index as usize;
                if b2[n].prim_count > 0 {
                    out.extend(&bvh.primitive_indices[f..f + b2[n].prim_count as usize]);
                } else {
                    todo.extend([f + 1, f]);
                }
            }
        };
        self.nodes.push(Node8::EMPTY);
        let mut queue = vec![(0usize, 0usize, 1usize)];
        let mut depth = 1;
        let mut prims = Vec::new();
        let mut kids = Vec::with_capacity(WIDTH);
        while let Some((n2, n8, d)) = queue.pop() {
            depth = depth.max(d);
            kids.clear();
            if costs.choice[n2][0] == Choice::Leaf {
                // Only at the root: a tree of one leaf.
                kids.push(n2);
            } else {
                costs.node_slots(b2, n2, &mut kids);
            }
            for (slot, &k) in kids.iter().enumerate() {
                let (lo, hi) = (b2[k].aabb.min, b2[k].aabb.max);
                for a in 0..3 {
                    self.nodes[n8].bounds[2 * a][slot] = lo[a];
                    self.nodes[n8].bounds[2 * a + 1][slot] = hi[a];
                }
                if costs.choice[k][0] == Choice::Leaf {
                    prims.clear();
                    gather(k, &mut prims);
                    let first = self.blocks.len() as u32;
                    for chunk in prims.chunks(4) {
                        let mut block = Tri4 {
                            v: [[[0.0; 4]; 3]; 3],
                            prim: [0; 4],
                        };
                        for lane in 0..4 {
                            let p = chunk[lane.min(chunk.len() - 1)];
                            block.prim[lane] = p;
                            for (vi, v) in triangles[p as usize].iter().enumerate() {
                                for a in 0..3 {
                                    block.v[vi][a][lane] = v[a];
                                }
                            }
                        }
                        self.blocks.push(block);
                    }
                    let count = self.blocks.len() - first as usize;
                    assert!(
                        count <= MAX_LEAF_BLOCKS,
                        "a BVH2 leaf of {} triangles",
                        prims.len()
                    );
                    self.nodes[n8].child[slot] = LEAF | ((count as u32 - 1) << COUNT_SHIFT) | first;
                } else {
                    let i = self.nodes.len();
                    self.nodes.push(Node8::EMPTY);
                    self.nodes[n8].child[slot] = i as u32;
                    queue.push((k, i, d + 1));
                }
            }
        }
        assert!(self.blocks.len() < 1 << COUNT_SHIFT, "too many triangles");
        // Each visit pops one slot and pushes at most eight.
        self.stack_need = (WIDTH - 1) * depth + 2;
    }

    /// The surface-area cost of the tree (the expected cost of a ray through the root's box,
    /// in node visits: [`COST_LEAF`] and [`COST_BLOCK`] per leaf and block), as
    /// [`collapse_costs`] counts it.
    #[cfg(test)]
    fn sah_cost(&self) -> f32 {
        let area = |n: &Node8, c: usize| {
            let e = [0, 1, 2].map(|a| n.bounds[2 * a + 1][c] - n.bounds[2 * a][c]);
            e[0] * e[1] + e[1] * e[2] + e[2] * e[0]
        };
        let root = &self.nodes[0];
        let (lo, hi) = (0..WIDTH).filter(|&c| root.child[c] != EMPTY).fold(
            (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY)),
            |(lo, hi), c| {
                let b = |k: usize| {
                    Vec3::new(
                        root.bounds[k][c],
                        root.bounds[k + 2][c],
                        root.bounds[k + 4][c],
                    )
                };
                (lo.min(b(0)), hi.max(b(1)))
            },
        );
        let e = hi - lo;
        let root_area = e.x * e.y + e.y * e.z + e.z * e.x;
        let mut total = root_area;
        for n in &self.nodes {
            for c in (0..WIDTH).filter(|&c| n.child[c] != EMPTY) {
                total += area(n, c)
                    * if n.child[c] & LEAF != 0 {
                        COST_LEAF + Self::leaf_range(n.child[c]).1 as f32 * COST_BLOCK
                    } else {
                        1.0
                    };
            }
        }
        total / root_area
    }
}

#[cfg(test)]
mod tests {
    use super::super::build::{bvh2, BVH2_PARAMS, BVH2_PARAMS_SMALL};
    use super::super::tests::bunny_rays;
    use super::*;

    /// The collapse's cost is the least over every way to collapse the BVH2 (checked by
    /// enumerating them on a small tree), and the tree it builds has the cost it predicts.
    #[test]
    fn collapse_is_the_least_cost_one_and_builds_what_it_costs() {
        let mesh = crate::scene::builtin::icosphere(Vec3::ZERO, 1.0, 0, false);
        let tris: Vec<[Vec3; 3]> = mesh
            .triangles
            .iter()
            .map(|t| t.map(|i| Vec3::from(mesh.positions[i as usize])))
            .collect();
        assert_eq!(tris.len(), 20);
        let bvh = bvh2(&tris, BVH2_PARAMS_SMALL);
        let b2 = &bvh.nodes;
        let area = |n: usize| {
            let e = b2[n].aabb.max - b2[n].aabb.min;
            e.x * e.y + e.y * e.z + e.z * e.x
        };
        fn tris_under(b2: &[obvhs::bvh2::node::Bvh2Node], n: usize) -> u32 {
            let f = b2[n].first_index as usize;
            if b2[n].prim_count > 0 {
                b2[n].prim_count
            } else {
                tris_under(b2, f) + tris_under(b2, f + 1)
            }
        }
        // Every frontier of subtree n (a set of disjoint subtrees covering its triangles) of at
        // most eight subtrees, listed explicitly.
        fn frontiers(b2: &[obvhs::bvh2::node::Bvh2Node], n: usize) -> Vec<Vec<usize>> {
            let mut out = vec![vec![n]];
            if b2[n].prim_count == 0 {
                let f = b2[n].first_index as usize;
                for l in frontiers(b2, f) {
                    for r in frontiers(b2, f + 1) {
                        if l.len() + r.len() <= WIDTH {
                            out.push([l.clone(), r].concat());
                        }
                    }
                }
            }
            out
        }
        // The least cost of subtree n as a BVH8 node: its area plus the least, over the
        // frontiers below it, of each slot's least cost as a leaf or as a node.
        fn node_cost(
            b2: &[obvhs::bvh2::node::Bvh2Node],
            n: usize,
            area: &dyn Fn(usize) -> f32,
        ) -> f32 {
            let f = b2[n].first_index as usize;
            let mut best = f32::INFINITY;
            for l in frontiers(b2, f) {
                for r in frontiers(b2, f + 1) {
                    if l.len() + r.len() > WIDTH {
                        continue;
                    }
                    let total: f32 = l
                        .iter()
                        .chain(&r)
                        .map(|&s| {
                            let count = tris_under(b2, s);
                            let leaf = if b2[s].prim_count > 0 || count <= COLLAPSE_LEAF_TRIS {
                                area(s)
                                    * (COST_LEAF + count.div_ceil(LEAF_TRIS) as f32 * COST_BLOCK)
                            } else {
                                f32::INFINITY
                            };
                            let node = if b2[s].prim_count > 0 {
                                f32::INFINITY
                            } else {
                                node_cost(b2, s, area)
                            };
                            leaf.min(node)
                        })
                        .sum();
                    best = best.min(total);
                }
            }
            area(n) + best
        }
        let enumerated = node_cost(b2, 0, &area);
        let costs = collapse_costs(&bvh);
        let dp = costs.cost[0][0];
        assert_eq!(costs.choice[0][0], Choice::Node);
        assert!(
            (dp - enumerated).abs() <= 1e-5 * enumerated,
            "collapse {dp} against {enumerated} enumerated"
        );
        // The built tree (the bunny: obvhs leaves of one triangle, 2 MB of blocks) costs what
        // the collapse predicts, up to the order of the sums.
        let (tris, _) = bunny_rays();
        let bvh = bvh2(&tris, BVH2_PARAMS);
        let predicted = collapse_costs(&bvh).cost[0][0] / {
            let e = bvh.nodes[0].aabb.max - bvh.nodes[0].aabb.min;
            e.x * e.y + e.y * e.z + e.z * e.x
        };
        let mut accel = Accel::build(&[]);
        accel.collapse(&bvh, &tris);
        let built = accel.sah_cost();
        assert!(
            (built - predicted).abs() <= 1e-3 * predicted,
            "built {built}, predicted {predicted}"
        );
    }
}
