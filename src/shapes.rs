//! Ground-truth parts with known CAD faces, for the partitioner's tests.
//!
//! Every generator meshes each CAD face itself, so the face of every element is known exactly
//! ([`Shape::cad_face`]), and so is every CAD edge between two faces with its true dihedral angle
//! ([`Shape::cad_edges`]). The meshes are conforming: neighbouring CAD faces share their nodes
//! along the common edge (one node per position), every element has a positive area and the
//! orientation is consistent within each CAD face and, for manifold shapes, across the whole
//! shape. All sizes are in mm; the output is deterministic (same options, same arrays).
//!
//! **Dihedral angle** here is the angle between the two faces' normals, in degrees: 0 for a flat
//! or tangent-continuous junction, 90 for a right-angle bend (whatever the sheet's side).
//!
//! | shape | elements | CAD faces (loops) | CAD edges | free-edge loops |
//! |---|---|---|---|---|
//! | [`plate_with_holes`] | tria | 1 (4) | none | 4 |
//! | [`l_bracket`], `radius = 0` | quad | 2 (1 each) | 1 sharp, `angle_deg` | 1 |
//! | [`l_bracket`], `radius > 0` | quad | 3 (1 each) | 2 tangent | 1 |
//! | [`hat_section`] | quad | 5 (1 each) | 4 sharp, 80° | 1 |
//! | [`box_with_rib`] | quad | 7 (1 each), rib part 2 | 8 sharp 90°, 2 coplanar (T-junctions) | 2 |
//! | [`tube`] | quad | 1 (2) | none | 2 |
//! | [`closed_box`] | quad | 6 (1 each) | 12 sharp, 90° | 0 |
//! | [`door_panel`] | tria | 5 (5, 2, 1, 2, 1) | 4 sharp, ≈ 45° | 3 |
//!
//! Structured quad shapes are profiles in the (x, z) plane extruded along y
//! ([`l_bracket`], [`hat_section`], [`box_with_rib`], [`tube`]), plus [`closed_box`] on an
//! integer lattice. Triangle shapes ([`plate_with_holes`], [`door_panel`]) come from one 2D
//! constrained Delaunay mesher (spade, with refinement) over a polygon with holes and interior
//! constraint polylines, so the mesh has edges exactly on every CAD edge.

use std::f64::consts::{FRAC_PI_2, TAU};

use glam::{DVec2, DVec3};
use spade::{
    AngleLimit, ConstrainedDelaunayTriangulation, Point2, RefinementParameters, Triangulation,
};
use thiserror::Error;

use crate::model::ShellKind;
use crate::view::{Face, NodeIdx, SurfaceView};

/// Default element size in mm of every generator except [`door_panel`].
pub const DEFAULT_H: f64 = 5.0;
/// Default element size in mm of [`door_panel`].
pub const DEFAULT_DOOR_H: f64 = 10.0;
/// Most elements a generator makes; a smaller `h` is refused.
pub const MAX_ELEMENTS: usize = 2_000_000;

/// A generated part with its ground-truth CAD faces and edges.
#[derive(Clone, Debug)]
pub struct Shape {
    /// Shape name (`"plate_with_holes"`, `"l_bracket_fillet"`...), for snapshot names.
    pub name: &'static str,
    /// The mesh: labels 1-based, parts and kinds set; `node_entities` / `elem_entities` empty.
    pub view: SurfaceView,
    /// Per element of `view`: index into [`Shape::cad_faces`].
    pub cad_face: Vec<u32>,
    /// The CAD faces.
    pub cad_faces: Vec<CadFace>,
    /// The CAD edges between two faces (one entry per pair of faces meeting along an edge).
    pub cad_edges: Vec<CadEdge>,
}

/// One CAD face of a [`Shape`].
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CadFace {
    /// Face name (`"top"`, `"bead_1_wall"`...).
    pub name: &'static str,
    /// Number of boundary loops of the face (1 for a face without holes).
    pub loops: usize,
}

/// A CAD edge: where two CAD faces meet.
#[derive(Clone, Debug, PartialEq)]
pub struct CadEdge {
    /// The two faces (indices into [`Shape::cad_faces`]), smaller first.
    pub faces: [u32; 2],
    /// True dihedral angle (between the faces' normals) in degrees; the mean along the edge when
    /// it varies (the door panel's beads).
    pub dihedral_deg: f64,
    /// False for a tangent-continuous junction (fillet to leg) or a coplanar one (the two halves
    /// of a wall split by a T-junction): no angle criterion can find it.
    pub sharp: bool,
}

/// Why a generator refused its options.
#[derive(Clone, Debug, Error, PartialEq)]
pub enum ShapeError {
    /// The element size is not a finite positive number, or so small the mesh would be huge.
    #[error(
        "{shape}: element size h = {h} mm is not usable: give a finite h of at least {min:.3} mm \
         (at most {MAX_ELEMENTS} elements)"
    )]
    ElementSize {
        /// The generator's shape name.
        shape: &'static str,
        /// The element size asked, mm.
        h: f64,
        /// The smallest usable element size for this shape, mm.
        min: f64,
    },
    /// An option other than `h` is out of range.
    #[error("{shape}: {option} = {value} is out of range: {expected}")]
    Option {
        /// The generator's shape name.
        shape: &'static str,
        /// The options field.
        option: &'static str,
        /// Its value.
        value: f64,
        /// What a usable value is.
        expected: &'static str,
    },
    /// The 2D mesher could not mesh the outline.
    #[error("{shape}: the 2D mesher failed ({reason}); try a larger element size h")]
    Mesher {
        /// The generator's shape name.
        shape: &'static str,
        /// What went wrong.
        reason: String,
    },
}

/// Every shape with its default options (both l-bracket variants), for snapshot loops.
pub fn all() -> Vec<Shape> {
    let sharp = LBracketOptions {
        radius: 0.0,
        ..Default::default()
    };
    [
        plate_with_holes(DEFAULT_H),
        l_bracket(sharp),
        l_bracket(LBracketOptions::default()),
        hat_section(DEFAULT_H),
        box_with_rib(DEFAULT_H),
        tube(DEFAULT_H),
        closed_box(DEFAULT_H),
        door_panel(DEFAULT_DOOR_H),
    ]
    .into_iter()
    .map(|s| s.expect("the default options of every shape are valid (tested)"))
    .collect()
}

// ---------------------------------------------------------------------------------------------
// Shapes
// ---------------------------------------------------------------------------------------------

/// A flat 200 × 100 plate in z = 0 (x 0..200, y 0..100) with two circular holes (r 10 at
/// (50, 50), r 15 at (140, 50)) and a rounded slot (a stadium 12 wide, arc centres (95, 30) and
/// (95, 70)); triangles of size about `h` (default [`DEFAULT_H`]).
///
/// One CAD face `plate` with 4 loops (outer, 2 holes, slot); no CAD edge. Topology: 1 component,
/// 4 boundary loops, no non-manifold edge.
pub fn plate_with_holes(h: f64) -> Result<Shape, ShapeError> {
    const NAME: &str = "plate_with_holes";
    check_h(NAME, h, 200.0 * 100.0 * 2.5 / 0.433)?;
    let outer = rounded_rect(DVec2::new(100.0, 50.0), DVec2::new(100.0, 50.0), 0.0, 0, h);
    let step = TAU / 24.0;
    let holes = vec![
        circle(DVec2::new(50.0, 50.0), 10.0, h, step),
        circle(DVec2::new(140.0, 50.0), 15.0, h, step),
        rounded_rect(DVec2::new(95.0, 50.0), DVec2::new(6.0, 26.0), 6.0, 6, h),
    ];
    let (pts, tris) = mesh_2d(NAME, &outer, &holes, &[], h)?;
    let mut m = Mesh::default();
    for p in &pts {
        m.node(DVec3::new(p.x, p.y, 0.0));
    }
    for t in tris {
        m.tri(t, 1, 0);
    }
    Ok(m.into_shape(
        NAME,
        vec![CadFace {
            name: "plate",
            loops: 4,
        }],
        vec![],
    ))
}

/// Options for [`l_bracket`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LBracketOptions {
    /// Element size in mm (default [`DEFAULT_H`]).
    pub h: f64,
    /// Bend radius in mm at the sheet's mid-surface (default 10; 0 = sharp bend).
    pub radius: f64,
    /// Element rows across the fillet when `radius > 0` (default 6: 15° a row at the default
    /// 90° bend; at least 1).
    pub rows: usize,
    /// Bend angle in degrees: the angle between the legs' normals, 0 < angle < 180 (default 90).
    pub angle_deg: f64,
}

impl Default for LBracketOptions {
    fn default() -> Self {
        LBracketOptions {
            h: DEFAULT_H,
            radius: 10.0,
            rows: 6,
            angle_deg: 90.0,
        }
    }
}

/// Two flat legs, 100 (along x, in z = 0) and 80 long, both 60 wide (y 0..60), meeting at a bend
/// of `angle_deg` (leg 2 rises toward +z); quads.
///
/// - `radius = 0` (`l_bracket_sharp`): faces `leg_1`, `leg_2` (1 loop each); one sharp CAD edge
///   with dihedral `angle_deg`.
/// - `radius > 0` (`l_bracket_fillet`): faces `leg_1`, `fillet` (a cylinder of that radius,
///   `rows` element rows), `leg_2`; two tangent CAD edges (dihedral 0, `sharp = false`).
///
/// Topology: 1 component, 1 boundary loop, manifold.
pub fn l_bracket(o: LBracketOptions) -> Result<Shape, ShapeError> {
    let name = if o.radius > 0.0 {
        "l_bracket_fillet"
    } else {
        "l_bracket_sharp"
    };
    check_h(name, o.h, 180.0 * 60.0)?;
    if !(o.radius.is_finite() && (0.0..=1000.0).contains(&o.radius)) {
        return Err(option(
            name,
            "radius",
            o.radius,
            "give 0 (sharp) to 1000 mm",
        ));
    }
    if !(o.angle_deg.is_finite() && o.angle_deg > 0.0 && o.angle_deg < 180.0) {
        let expected = "give a bend angle between 0 and 180 degrees, exclusive";
        return Err(option(name, "angle_deg", o.angle_deg, expected));
    }
    let elements = (segments(180.0, o.h) + o.rows.min(MAX_ELEMENTS)) * segments(60.0, o.h);
    if o.radius > 0.0 && (o.rows == 0 || elements > MAX_ELEMENTS) {
        let expected = "give at least 1 element row across the fillet, and not so many that the \
                        bracket gets more than 2 000 000 elements (MAX_ELEMENTS)";
        return Err(option(name, "rows", o.rows as f64, expected));
    }
    let theta = o.angle_deg.to_radians();
    let mut p = Profile::start(DVec2::ZERO);
    p.line(DVec2::new(100.0, 0.0), segments(100.0, o.h), 0, 1);
    let (faces, edges) = if o.radius > 0.0 {
        let c = DVec2::new(100.0, o.radius);
        p.arc(c, theta, o.rows, 1, 1);
        let dir = DVec2::new(theta.cos(), theta.sin());
        p.line(p.here() + 80.0 * dir, segments(80.0, o.h), 2, 1);
        let faces = vec![face("leg_1", 1), face("fillet", 1), face("leg_2", 1)];
        (faces, vec![edge(0, 1, 0.0, false), edge(1, 2, 0.0, false)])
    } else {
        let dir = DVec2::new(theta.cos(), theta.sin());
        p.line(p.here() + 80.0 * dir, segments(80.0, o.h), 1, 1);
        let faces = vec![face("leg_1", 1), face("leg_2", 1)];
        (faces, vec![edge(0, 1, o.angle_deg, true)])
    };
    Ok(p.extrude(60.0, segments(60.0, o.h))
        .into_shape(name, faces, edges))
}

/// A hat profile in the (x, z) plane extruded 200 along y; quads of size about `h` (default
/// [`DEFAULT_H`]). Profile: flange 30 (z = 0), wall rising 40 drafted so the wall-to-flange angle
/// is 100° (a dihedral of 80°), top 60 (z = 40), wall, flange 30.
///
/// Faces `flange_1`, `wall_1`, `top`, `wall_2`, `flange_2` (1 loop each); 4 sharp CAD edges of
/// 80°. Topology: 1 component, 1 boundary loop, manifold.
pub fn hat_section(h: f64) -> Result<Shape, ShapeError> {
    const NAME: &str = "hat_section";
    check_h(NAME, h, 210.0 * 200.0)?;
    let draft = 80f64.to_radians(); // wall direction from +x
    let wall = 40.0 / draft.sin();
    let run = 40.0 / draft.tan();
    let pts = [
        DVec2::new(30.0, 0.0),
        DVec2::new(30.0 + run, 40.0),
        DVec2::new(90.0 + run, 40.0),
        DVec2::new(90.0 + 2.0 * run, 0.0),
        DVec2::new(120.0 + 2.0 * run, 0.0),
    ];
    let lens = [30.0, wall, 60.0, wall, 30.0];
    let mut p = Profile::start(DVec2::ZERO);
    for (f, (q, len)) in pts.iter().zip(lens).enumerate() {
        p.line(*q, segments(len, h), f as u32, 1);
    }
    let names = ["flange_1", "wall_1", "top", "wall_2", "flange_2"];
    let faces = names.iter().map(|n| face(n, 1)).collect();
    let edges = (0..4).map(|f| edge(f, f + 1, 80.0, true)).collect();
    Ok(p.extrude(200.0, segments(200.0, h))
        .into_shape(NAME, faces, edges))
}

/// A rectangular box section 80 (x 0..80) × 60 (z 0..60) extruded 200 along y, open ends, with an
/// internal rib plate at x = 40 joining the bottom and top walls over the full length; quads of
/// size about `h` (default [`DEFAULT_H`]). The box is part 1, the rib part 2.
///
/// Faces (1 loop each): `top_left`, `top_right`, `bottom_left`, `bottom_right`, `left_wall`,
/// `right_wall`, `rib`. CAD edges: the 4 box corners (90°, sharp); at each T-junction (x = 40,
/// z = 0 and z = 60, non-manifold mesh edges) rib-to-wall twice (90°, sharp) and the two wall
/// halves (0°, `sharp = false`: the junction, not an angle, separates them). Topology:
/// 1 component, 2 boundary loops (one per open end, the rib's end joining the box's),
/// `2 × segments along y` non-manifold edges.
pub fn box_with_rib(h: f64) -> Result<Shape, ShapeError> {
    const NAME: &str = "box_with_rib";
    check_h(NAME, h, 340.0 * 200.0)?;
    let (nx, nz) = (segments(40.0, h), segments(60.0, h));
    let mut p = Profile::start(DVec2::ZERO);
    let bottom_mid = p.line(DVec2::new(40.0, 0.0), nx, 2, 1);
    p.line(DVec2::new(80.0, 0.0), nx, 3, 1);
    p.line(DVec2::new(80.0, 60.0), nz, 5, 1);
    let top_mid = p.line(DVec2::new(40.0, 60.0), nx, 1, 1);
    p.line(DVec2::new(0.0, 60.0), nx, 0, 1);
    p.line_to_node(0, nz, 4, 1);
    p.jump(bottom_mid);
    p.line_to_node(top_mid, nz, 6, 2);
    let names = [
        "top_left",
        "top_right",
        "bottom_left",
        "bottom_right",
        "left_wall",
        "right_wall",
        "rib",
    ];
    let faces = names.iter().map(|n| face(n, 1)).collect();
    let edges = vec![
        edge(0, 4, 90.0, true),
        edge(2, 4, 90.0, true),
        edge(1, 5, 90.0, true),
        edge(3, 5, 90.0, true),
        edge(0, 1, 0.0, false),
        edge(0, 6, 90.0, true),
        edge(1, 6, 90.0, true),
        edge(2, 3, 0.0, false),
        edge(2, 6, 90.0, true),
        edge(3, 6, 90.0, true),
    ];
    Ok(p.extrude(200.0, segments(200.0, h))
        .into_shape(NAME, faces, edges))
}

/// An open cylinder of radius 25 around the y axis (centre x = z = 0), length 150 (y 0..150);
/// quads of size about `h` (default [`DEFAULT_H`]), at least 8 around.
///
/// One CAD face `tube` with 2 loops and no CAD edge: the partitioner must cut it by itself.
/// Topology: 1 component, 2 boundary loops, manifold.
pub fn tube(h: f64) -> Result<Shape, ShapeError> {
    const NAME: &str = "tube";
    check_h(NAME, h, 160.0 * 150.0)?;
    let n = segments(TAU * 25.0, h).max(8);
    let mut p = Profile::start(DVec2::new(25.0, 0.0));
    p.arc(DVec2::ZERO, TAU * (n - 1) as f64 / n as f64, n - 1, 0, 1);
    p.line_to_node(0, 1, 0, 1);
    let faces = vec![face("tube", 2)];
    Ok(p.extrude(150.0, segments(150.0, h))
        .into_shape(NAME, faces, vec![]))
}

/// The closed surface of the cube [0, 50]³; quads of size about `h` (default [`DEFAULT_H`]),
/// normals outward.
///
/// Faces `x_min`, `x_max`, `y_min`, `y_max`, `z_min`, `z_max` (1 loop each); 12 sharp CAD edges
/// of 90°. Topology: 1 component, no free edge, manifold.
pub fn closed_box(h: f64) -> Result<Shape, ShapeError> {
    const NAME: &str = "closed_box";
    check_h(NAME, h, 6.0 * 50.0 * 50.0)?;
    let n = segments(50.0, h) as u32;
    let step = 50.0 / n as f64;
    let mut m = Mesh::default();
    let mut ids = rustc_hash::FxHashMap::<[u32; 3], u32>::default();
    let mut names = Vec::new();
    for axis in 0..3 {
        for side in [0, n] {
            // Tangent axes (u, v) with e_u × e_v the outward normal.
            let (u, v) = if side == n {
                ((axis + 1) % 3, (axis + 2) % 3)
            } else {
                ((axis + 2) % 3, (axis + 1) % 3)
            };
            let f = names.len() as u32;
            names.push(["x_min", "x_max", "y_min", "y_max", "z_min", "z_max"][f as usize]);
            let mut node = |i: u32, j: u32| {
                let mut k = [0u32; 3];
                (k[axis], k[u], k[v]) = (side, i, j);
                *ids.entry(k)
                    .or_insert_with(|| m.node(DVec3::from_array(k.map(|c| c as f64 * step))))
            };
            let mut quads = Vec::with_capacity((n * n) as usize);
            for j in 0..n {
                for i in 0..n {
                    quads.push([
                        node(i, j),
                        node(i + 1, j),
                        node(i + 1, j + 1),
                        node(i, j + 1),
                    ]);
                }
            }
            for q in quads {
                m.quad(q, 1, f);
            }
        }
    }
    let faces = names.iter().map(|n| face(n, 1)).collect();
    let mut edges = Vec::new();
    for a in 0..6u32 {
        for b in a + 1..6 {
            if a / 2 != b / 2 {
                edges.push(edge(a, b, 90.0, true));
            }
        }
    }
    Ok(m.into_shape(NAME, faces, edges))
}

/// A gently curved outer panel 600 × 400 (x 0..600, y 0..400) with two circular holes (r 25 at
/// (100, 200) and (500, 200)) and two raised beads; triangles of size about `h` (default
/// [`DEFAULT_DOOR_H`]), meshed in (x, y) with every CAD edge a constraint polyline, then lifted.
///
/// Panel height `z = 1.5e-4 (x − 300)² + 2e-4 (y − 200)²` (a shallow bowl: below 1° of bend per
/// element edge at the default h). Each bead is a rounded rectangle 200 × 60 with corner radius
/// 20 (centres (300, 120) and (300, 280)) where the panel rises 8 over a wall 8 wide (a 45° wall;
/// its top outline is the outline offset 8 inward, corner radius 12), then stays 8 above the
/// panel surface. Corner arcs use 5° steps; the walls bend up to about 8° between elements in
/// the corners (a 45° cone of radius 12 to 20), the panel and the tops under 1°.
///
/// Faces: `panel` (5 loops: outer, 2 holes, 2 bead outlines), per bead `bead_k_wall` (2 loops)
/// and `bead_k_top` (1 loop). CAD edges: panel-to-wall and wall-to-top per bead, sharp, the
/// dihedral the mean of the exact one along the edge (45° plus or minus the panel's slope).
/// Topology: 1 component, 3 boundary loops, manifold.
pub fn door_panel(h: f64) -> Result<Shape, ShapeError> {
    const NAME: &str = "door_panel";
    check_h(NAME, h, 600.0 * 400.0 * 2.5 / 0.433)?;
    let outer = rounded_rect(
        DVec2::new(300.0, 200.0),
        DVec2::new(300.0, 200.0),
        0.0,
        0,
        h,
    );
    let step = TAU / 32.0;
    let holes = vec![
        circle(DVec2::new(100.0, 200.0), 25.0, h, step),
        circle(DVec2::new(500.0, 200.0), 25.0, h, step),
    ];
    let beads = [
        Bead::new(DVec2::new(300.0, 120.0)),
        Bead::new(DVec2::new(300.0, 280.0)),
    ];
    let n_arc = 18; // 5° steps
    let outlines: Vec<[Vec<DVec2>; 2]> = beads
        .iter()
        .map(|b| {
            let lo = rounded_rect(b.center, b.half, BEAD_R, n_arc, h);
            let hi = rounded_rect(b.center, b.half - BEAD_WALL, BEAD_R - BEAD_WALL, n_arc, h);
            [lo, hi]
        })
        .collect();
    let inner: Vec<Vec<DVec2>> = outlines.iter().flatten().cloned().collect();
    let (pts, tris) = mesh_2d(NAME, &outer, &holes, &inner, h)?;
    let mut m = Mesh::default();
    for p in &pts {
        let rise: f64 = outlines.iter().map(|[lo, hi]| bead_rise(*p, lo, hi)).sum();
        m.node(DVec3::new(p.x, p.y, door_z(*p) + rise));
    }
    for t in tris {
        let c = (pts[t[0] as usize] + pts[t[1] as usize] + pts[t[2] as usize]) / 3.0;
        let mut f = 0;
        for (b, [lo, hi]) in outlines.iter().enumerate() {
            if inside(c, hi) {
                f = 2 * b as u32 + 2;
            } else if inside(c, lo) {
                f = 2 * b as u32 + 1;
            }
        }
        m.tri(t, 1, f);
    }
    let faces = vec![
        face("panel", 5),
        face("bead_1_wall", 2),
        face("bead_1_top", 1),
        face("bead_2_wall", 2),
        face("bead_2_top", 1),
    ];
    let mut edges = Vec::new();
    for (k, b) in beads.iter().enumerate() {
        let w = 2 * k as u32 + 1;
        edges.push(edge(0, w, b.dihedral(false), true));
        edges.push(edge(w, w + 1, b.dihedral(true), true));
    }
    Ok(m.into_shape(NAME, faces, edges))
}

const BEAD_R: f64 = 20.0;
const BEAD_WALL: f64 = 8.0;
const BEAD_RISE: f64 = 8.0;

/// Panel surface height of [`door_panel`] and its gradient.
fn door_z(p: DVec2) -> f64 {
    1.5e-4 * (p.x - 300.0).powi(2) + 2e-4 * (p.y - 200.0).powi(2)
}

fn door_grad(p: DVec2) -> DVec2 {
    DVec2::new(3e-4 * (p.x - 300.0), 4e-4 * (p.y - 200.0))
}

/// Height of a point above the panel surface due to one bead (outline `lo`, top outline `hi`):
/// 0 outside, `BEAD_RISE` on the top, linear in the distance across the wall.
fn bead_rise(p: DVec2, lo: &[DVec2], hi: &[DVec2]) -> f64 {
    const EPS: f64 = 1e-9;
    let d_lo = polyline_distance(p, lo);
    if d_lo < EPS {
        return 0.0;
    }
    let d_hi = polyline_distance(p, hi);
    if d_hi < EPS || inside(p, hi) {
        BEAD_RISE
    } else if inside(p, lo) {
        BEAD_RISE * d_lo / (d_lo + d_hi)
    } else {
        0.0
    }
}

/// A bead of [`door_panel`]: a rounded rectangle 200 × 60, corner radius [`BEAD_R`].
struct Bead {
    center: DVec2,
    half: DVec2,
}

impl Bead {
    fn new(center: DVec2) -> Bead {
        Bead {
            center,
            half: DVec2::new(100.0, 30.0),
        }
    }

    /// Mean exact dihedral in degrees along the wall's bottom (`top = false`) or top outline.
    fn dihedral(&self, top: bool) -> f64 {
        let (half, r) = if top {
            (self.half - BEAD_WALL, BEAD_R - BEAD_WALL)
        } else {
            (self.half, BEAD_R)
        };
        let normal = |g: DVec2| DVec3::new(-g.x, -g.y, 1.0).normalize();
        let (mut sum, mut len) = (0.0, 0.0);
        for (p, out, w) in rounded_rect_samples(self.center, half, r, 0.1) {
            let g = door_grad(p);
            let wall = normal(g - out * (BEAD_RISE / BEAD_WALL));
            let flat = normal(g); // panel below, top above: both follow the panel's slope
            sum += w * wall.angle_between(flat).to_degrees();
            len += w;
        }
        sum / len
    }
}

/// Points along an exact rounded rectangle about every `step` mm: (point, outward unit normal,
/// arc length it stands for).
fn rounded_rect_samples(c: DVec2, half: DVec2, r: f64, step: f64) -> Vec<(DVec2, DVec2, f64)> {
    let mut out = Vec::new();
    let inner = half - r;
    for k in 0..4 {
        let a0 = -FRAC_PI_2 + k as f64 * FRAC_PI_2;
        let sign = corner_sign(k);
        let cc = c + sign * inner;
        let n = segments(r * FRAC_PI_2, step);
        for i in 0..n {
            let a = a0 + (i as f64 + 0.5) * FRAC_PI_2 / n as f64;
            let dir = DVec2::new(a.cos(), a.sin());
            out.push((cc + r * dir, dir, r * FRAC_PI_2 / n as f64));
        }
        // The straight side after this corner.
        let dir = side_dir(k);
        let next = c + corner_sign(k + 1) * inner;
        let len = cc.distance(next);
        let n = segments(len, step);
        for i in 0..n {
            let t = (i as f64 + 0.5) / n as f64;
            out.push((lerp(cc, next, t) + r * dir, dir, len / n as f64));
        }
    }
    out
}

/// Corner `k` (mod 4) of a rectangle counter-clockwise from the bottom right, as signs.
fn corner_sign(k: usize) -> DVec2 {
    [
        DVec2::new(1.0, -1.0),
        DVec2::new(1.0, 1.0),
        DVec2::new(-1.0, 1.0),
        DVec2::new(-1.0, -1.0),
    ][k % 4]
}

/// Outward normal of the straight side after corner `k` of [`corner_sign`], exact (no trig:
/// the sides of an axis-aligned outline stay exactly straight).
fn side_dir(k: usize) -> DVec2 {
    [DVec2::X, DVec2::Y, DVec2::NEG_X, DVec2::NEG_Y][k % 4]
}

// ---------------------------------------------------------------------------------------------
// Building blocks
// ---------------------------------------------------------------------------------------------

fn face(name: &'static str, loops: usize) -> CadFace {
    CadFace { name, loops }
}

fn edge(a: u32, b: u32, dihedral_deg: f64, sharp: bool) -> CadEdge {
    CadEdge {
        faces: [a.min(b), a.max(b)],
        dihedral_deg,
        sharp,
    }
}

fn option(
    shape: &'static str,
    option: &'static str,
    value: f64,
    expected: &'static str,
) -> ShapeError {
    ShapeError::Option {
        shape,
        option,
        value,
        expected,
    }
}

/// Refuse a non-finite or non-positive `h`, or one that gives more than [`MAX_ELEMENTS`]
/// elements over `area_factor` (≈ elements × h²: area / h² for quads).
fn check_h(shape: &'static str, h: f64, area_factor: f64) -> Result<(), ShapeError> {
    let min = (area_factor / MAX_ELEMENTS as f64).sqrt();
    if h.is_finite() && h >= min {
        Ok(())
    } else {
        Err(ShapeError::ElementSize { shape, h, min })
    }
}

/// `a + (b − a) t`: exact where `a` and `b` share a coordinate (glam's `lerp` is not).
fn lerp(a: DVec2, b: DVec2, t: f64) -> DVec2 {
    a + (b - a) * t
}

/// Number of segments of size at most `h` over `len` (at least 1).
fn segments(len: f64, h: f64) -> usize {
    ((len / h).ceil() as usize).max(1)
}

/// A growing mesh: nodes, elements, their parts and CAD faces.
#[derive(Default)]
struct Mesh {
    pos: Vec<DVec3>,
    elems: Vec<Face>,
    kinds: Vec<ShellKind>,
    parts: Vec<u64>,
    cad: Vec<u32>,
}

impl Mesh {
    fn node(&mut self, p: DVec3) -> u32 {
        self.pos.push(p);
        self.pos.len() as u32 - 1
    }

    fn quad(&mut self, n: [u32; 4], part: u64, cad: u32) {
        self.push(n.map(NodeIdx), ShellKind::Quad4, part, cad);
    }

    fn tri(&mut self, n: [u32; 3], part: u64, cad: u32) {
        let n = [
            NodeIdx(n[0]),
            NodeIdx(n[1]),
            NodeIdx(n[2]),
            NodeIdx::INVALID,
        ];
        self.push(n, ShellKind::Tria3, part, cad);
    }

    fn push(&mut self, n: [NodeIdx; 4], kind: ShellKind, part: u64, cad: u32) {
        self.elems.push(Face { n });
        self.kinds.push(kind);
        self.parts.push(part);
        self.cad.push(cad);
    }

    fn into_shape(
        self,
        name: &'static str,
        cad_faces: Vec<CadFace>,
        cad_edges: Vec<CadEdge>,
    ) -> Shape {
        let view = SurfaceView {
            node_labels: (1..=self.pos.len() as u64).collect(),
            positions: self.pos,
            elem_labels: (1..=self.elems.len() as u64).collect(),
            elems: self.elems,
            parts: self.parts,
            kinds: self.kinds,
            ..Default::default()
        };
        Shape {
            name,
            view,
            cad_face: self.cad,
            cad_faces,
            cad_edges,
        }
    }
}

/// A profile in the (x, z) plane: chains of segments between shared points, each segment tagged
/// with its CAD face and part. Extruded along y into quads.
struct Profile {
    pts: Vec<DVec2>,
    /// (from, to, CAD face, part); the quads' normal is (to − from, 0) × ŷ.
    segs: Vec<(usize, usize, u32, u64)>,
    cur: usize,
}

impl Profile {
    fn start(p: DVec2) -> Profile {
        Profile {
            pts: vec![p],
            segs: Vec::new(),
            cur: 0,
        }
    }

    fn here(&self) -> DVec2 {
        self.pts[self.cur]
    }

    /// Continue from point `k` (an existing point).
    fn jump(&mut self, k: usize) {
        self.cur = k;
    }

    /// A straight line of `n` segments to a new point `to`; returns its index.
    fn line(&mut self, to: DVec2, n: usize, face: u32, part: u64) -> usize {
        let from = self.here();
        let inner: Vec<DVec2> = (1..n)
            .map(|i| lerp(from, to, i as f64 / n as f64))
            .collect();
        self.pts.push(to);
        let end = self.pts.len() - 1;
        self.chain(inner, end, face, part);
        end
    }

    /// A straight line of `n` segments to the existing point `k`.
    fn line_to_node(&mut self, k: usize, n: usize, face: u32, part: u64) {
        let (from, to) = (self.here(), self.pts[k]);
        let inner: Vec<DVec2> = (1..n)
            .map(|i| lerp(from, to, i as f64 / n as f64))
            .collect();
        self.chain(inner, k, face, part);
    }

    /// An arc of `n` segments around `c` from the current point, turning counter-clockwise by
    /// `sweep` radians.
    fn arc(&mut self, c: DVec2, sweep: f64, n: usize, face: u32, part: u64) {
        let d = self.here() - c;
        let (r, a0) = (d.length(), d.y.atan2(d.x));
        let at = |t: f64| {
            let a = a0 + sweep * t;
            c + r * DVec2::new(a.cos(), a.sin())
        };
        let inner: Vec<DVec2> = (1..n).map(|i| at(i as f64 / n as f64)).collect();
        self.pts.push(at(1.0));
        let end = self.pts.len() - 1;
        self.chain(inner, end, face, part);
    }

    fn chain(&mut self, inner: Vec<DVec2>, end: usize, face: u32, part: u64) {
        let mut prev = self.cur;
        for p in inner {
            self.pts.push(p);
            let k = self.pts.len() - 1;
            self.segs.push((prev, k, face, part));
            prev = k;
        }
        self.segs.push((prev, end, face, part));
        self.cur = end;
    }

    /// Extrude over y in 0..`len` with `n` element rows.
    fn extrude(&self, len: f64, n: usize) -> Mesh {
        let mut m = Mesh::default();
        let np = self.pts.len();
        for j in 0..=n {
            let y = len * j as f64 / n as f64;
            for p in &self.pts {
                m.node(DVec3::new(p.x, y, p.y));
            }
        }
        for &(a, b, face, part) in &self.segs {
            for j in 0..n {
                let (r0, r1) = (j * np, (j + 1) * np);
                let q = [r0 + a, r0 + b, r1 + b, r1 + a].map(|k| k as u32);
                m.quad(q, part, face);
            }
        }
        m
    }
}

/// A closed circle polyline (counter-clockwise), segments at most `h` and `max_step` radians.
fn circle(c: DVec2, r: f64, h: f64, max_step: f64) -> Vec<DVec2> {
    let n = segments(TAU * r, h)
        .max((TAU / max_step).ceil() as usize)
        .max(3);
    (0..n)
        .map(|i| {
            let a = TAU * i as f64 / n as f64;
            c + r * DVec2::new(a.cos(), a.sin())
        })
        .collect()
}

/// A closed rounded-rectangle polyline (counter-clockwise) of half sizes `half`, corner radius
/// `r` with `n_arc` segments a corner, sides split into segments of at most `h`. Two such
/// outlines with equal side lengths get equal point counts.
fn rounded_rect(c: DVec2, half: DVec2, r: f64, n_arc: usize, h: f64) -> Vec<DVec2> {
    let mut out = Vec::new();
    let inner = half - r;
    for k in 0..4 {
        let a0 = -FRAC_PI_2 + k as f64 * FRAC_PI_2;
        let cc = c + corner_sign(k) * inner;
        for i in 0..n_arc {
            let a = a0 + FRAC_PI_2 * i as f64 / n_arc as f64;
            out.push(cc + r * DVec2::new(a.cos(), a.sin()));
        }
        let dir = side_dir(k);
        let (from, to) = (cc + r * dir, c + corner_sign(k + 1) * inner + r * dir);
        let len = from.distance(to);
        if len > 1e-9 {
            let n = segments(len, h);
            out.extend((0..n).map(|j| lerp(from, to, j as f64 / n as f64)));
        }
    }
    out
}

/// Crossing-number point-in-polygon test (closed polyline).
fn inside(p: DVec2, poly: &[DVec2]) -> bool {
    let mut odd = false;
    for (i, a) in poly.iter().enumerate() {
        let b = poly[(i + 1) % poly.len()];
        if (a.y > p.y) != (b.y > p.y) && p.x < a.x + (p.y - a.y) / (b.y - a.y) * (b.x - a.x) {
            odd = !odd;
        }
    }
    odd
}

/// Distance from `p` to a closed polyline.
fn polyline_distance(p: DVec2, poly: &[DVec2]) -> f64 {
    let mut best = f64::INFINITY;
    for (i, a) in poly.iter().enumerate() {
        let b = poly[(i + 1) % poly.len()];
        let ab = b - *a;
        let t = ((p - *a).dot(ab) / ab.length_squared().max(f64::MIN_POSITIVE)).clamp(0.0, 1.0);
        best = best.min(p.distance(*a + t * ab));
    }
    best
}

/// The 2D polygon-with-holes mesher: triangles of size about `h` (max area 0.6 h², min angle
/// 25°) inside the closed polyline `outer` and outside every closed polyline of `holes`, with
/// mesh edges along every closed polyline of `inner` (interior constraints). Constraint
/// segments may be split (the new points lie on them). Returns points and counter-clockwise
/// triangles; points in holes are dropped. Deterministic.
fn mesh_2d(
    shape: &'static str,
    outer: &[DVec2],
    holes: &[Vec<DVec2>],
    inner: &[Vec<DVec2>],
    h: f64,
) -> Result<(Vec<DVec2>, Vec<[u32; 3]>), ShapeError> {
    let fail = |reason: String| ShapeError::Mesher { shape, reason };
    let mut cdt = ConstrainedDelaunayTriangulation::<Point2<f64>>::new();
    let loops = std::iter::once(outer).chain(holes.iter().map(|l| &l[..]));
    for poly in loops.chain(inner.iter().map(|l| &l[..])) {
        let mut ids = Vec::with_capacity(poly.len());
        for p in poly {
            let v = cdt
                .insert(Point2::new(p.x, p.y))
                .map_err(|e| fail(format!("{e:?}")))?;
            ids.push(v);
        }
        for (i, &a) in ids.iter().enumerate() {
            let b = ids[(i + 1) % ids.len()];
            if a != b {
                if !cdt.can_add_constraint(a, b) {
                    return Err(fail("two outlines cross".into()));
                }
                cdt.add_constraint(a, b);
            }
        }
    }
    let max_area = 0.6 * h * h;
    let area: f64 = {
        let mut a = 0.0;
        for (i, p) in outer.iter().enumerate() {
            a += p.perp_dot(outer[(i + 1) % outer.len()]);
        }
        a.abs() / 2.0
    };
    let budget = (4.0 * area / max_area) as usize + 20 * cdt.num_vertices() + 1000;
    let params = RefinementParameters::<f64>::new()
        .with_angle_limit(AngleLimit::from_deg(25.0))
        .with_max_allowed_area(max_area)
        .with_max_additional_vertices(budget);
    if !cdt.refine(params).refinement_complete {
        return Err(fail(format!(
            "refinement needed more than {budget} extra points"
        )));
    }
    let all: Vec<DVec2> = cdt
        .vertices()
        .map(|v| DVec2::new(v.position().x, v.position().y))
        .collect();
    let mut keep = vec![u32::MAX; all.len()];
    let mut pts = Vec::new();
    let mut tris = Vec::new();
    for f in cdt.inner_faces() {
        let v = f.vertices().map(|v| v.fix().index());
        let c = (all[v[0]] + all[v[1]] + all[v[2]]) / 3.0;
        if !inside(c, outer) || holes.iter().any(|hole| inside(c, hole)) {
            continue;
        }
        let mut t = v.map(|k| {
            if keep[k] == u32::MAX {
                keep[k] = pts.len() as u32;
                pts.push(all[k]);
            }
            keep[k]
        });
        if (all[v[1]] - all[v[0]]).perp_dot(all[v[2]] - all[v[0]]) < 0.0 {
            t.swap(1, 2);
        }
        tris.push(t);
    }
    Ok((pts, tris))
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeMap;

    use super::*;
    use crate::systems::topology::{topology, EdgeTable, UnionFind};

    /// What the doc comment of each shape promises about its topology.
    struct Expect {
        boundary_loops: usize,
        /// Total length of the free edges (the exact boundary; polylines are a bit shorter).
        boundary_length: f64,
        /// Total length of the non-manifold edges.
        non_manifold_length: f64,
    }

    fn expect(name: &str) -> Expect {
        let e = |boundary_loops, boundary_length, non_manifold_length| Expect {
            boundary_loops,
            boundary_length,
            non_manifold_length,
        };
        let hat_profile = 120.0 + 2.0 * 40.0 / 80f64.to_radians().sin();
        match name {
            "plate_with_holes" => e(4, 600.0 + TAU * 25.0 + 80.0 + TAU * 6.0, 0.0),
            "l_bracket_sharp" => e(1, 2.0 * 180.0 + 120.0, 0.0),
            "l_bracket_fillet" => e(1, 2.0 * (180.0 + 10.0 * FRAC_PI_2) + 120.0, 0.0),
            "hat_section" => e(1, 2.0 * hat_profile + 400.0, 0.0),
            "box_with_rib" => e(2, 2.0 * (280.0 + 60.0), 400.0),
            "tube" => e(2, 2.0 * TAU * 25.0, 0.0),
            "closed_box" => e(0, 0.0, 0.0),
            "door_panel" => {
                // The outline and holes lifted onto the curved panel, by fine sampling.
                let lifted = |at: &dyn Fn(f64) -> DVec2| {
                    let p = |t: f64| at(t).extend(door_z(at(t)));
                    let n = 20_000;
                    (0..n)
                        .map(|i| p(i as f64 / n as f64).distance(p((i + 1) as f64 / n as f64)))
                        .sum::<f64>()
                };
                let corners = [[0.0, 0.0], [600.0, 0.0], [600.0, 400.0], [0.0, 400.0]];
                let mut len = 0.0;
                for k in 0..4 {
                    let (a, b) = (corners[k], corners[(k + 1) % 4]);
                    len += lifted(&|t| lerp(DVec2::from(a), DVec2::from(b), t));
                }
                for c in [DVec2::new(100.0, 200.0), DVec2::new(500.0, 200.0)] {
                    len += lifted(&|t| c + 25.0 * DVec2::from_angle(TAU * t));
                }
                e(3, len, 0.0)
            }
            other => panic!("no expectation for shape {other}"),
        }
    }

    fn corner(v: &SurfaceView, n: NodeIdx) -> DVec3 {
        v.positions[n.idx()]
    }

    /// Unit normal of element `e` (quads: cross product of the diagonals).
    fn normal(v: &SurfaceView, e: usize) -> DVec3 {
        let c = v.elems[e].corners();
        let p = |i: usize| corner(v, c[i]);
        let n = if c.len() == 3 {
            (p(1) - p(0)).cross(p(2) - p(0))
        } else {
            (p(2) - p(0)).cross(p(3) - p(1))
        };
        n.normalize_or_zero()
    }

    /// True when element `f` has the side a → b.
    fn runs(f: &Face, a: NodeIdx, b: NodeIdx) -> bool {
        let c = f.corners();
        (0..c.len()).any(|i| c[i] == a && c[(i + 1) % c.len()] == b)
    }

    fn edge_length(v: &SurfaceView, t: &EdgeTable, k: usize) -> f64 {
        let [a, b] = t.edges[k];
        corner(v, a).distance(corner(v, b))
    }

    /// Per pair of faces (equal for an edge inside a face): (Σ angle·length, Σ length, max angle,
    /// mesh edges).
    fn dihedrals(s: &Shape) -> BTreeMap<[u32; 2], (f64, f64, f64, usize)> {
        let v = &s.view;
        let t = EdgeTable::build(v);
        let mut out = BTreeMap::<[u32; 2], (f64, f64, f64, usize)>::new();
        for k in 0..t.len() {
            let es = t.elements_of(k);
            for (i, a) in es.iter().enumerate() {
                for b in &es[i + 1..] {
                    let (fa, fb) = (s.cad_face[a.0 as usize], s.cad_face[b.0 as usize]);
                    let angle = normal(v, a.0 as usize)
                        .angle_between(normal(v, b.0 as usize))
                        .to_degrees();
                    let len = edge_length(v, &t, k);
                    let r = out.entry([fa.min(fb), fa.max(fb)]).or_default();
                    r.0 += angle * len;
                    r.1 += len;
                    r.2 = r.2.max(angle);
                    r.3 += 1;
                }
            }
        }
        out
    }

    fn check_topology(s: &Shape) {
        let v = &s.view;
        let e = expect(s.name);
        let topo = topology(v);
        assert_eq!(topo.duplicate_nodes, 0, "{}", s.name);
        assert_eq!(topo.unused_nodes, 0, "{}", s.name);
        assert_eq!(topo.elements_with_repeated_nodes, 0, "{}", s.name);
        assert_eq!(topo.components, 1, "{}", s.name);
        assert_eq!(topo.boundary_loops, e.boundary_loops, "{}", s.name);
        // No two nodes nearly at one place either (a seam meshed twice would show here).
        let mut p: Vec<DVec3> = v.positions.clone();
        p.sort_by(|a, b| a.x.total_cmp(&b.x));
        for (i, a) in p.iter().enumerate() {
            for b in p[i + 1..].iter().take_while(|b| b.x - a.x < 0.01) {
                assert!(a.distance(*b) >= 0.01, "{}: nodes at {a} and {b}", s.name);
            }
        }
        let t = EdgeTable::build(v);
        let free: f64 = t.free_edges().map(|k| edge_length(v, &t, k)).sum();
        // Inscribed polylines are a little shorter than the curves (an octagon tube by 2.6%).
        let exact = e.boundary_length;
        assert!(
            free <= exact + 1e-9 && free >= 0.97 * exact,
            "{}: free edges {free} mm long, expected {}",
            s.name,
            e.boundary_length
        );
        let nm: Vec<usize> = t.non_manifold_edges().collect();
        let nm_len: f64 = nm.iter().map(|&k| edge_length(v, &t, k)).sum();
        assert!(
            (nm_len - e.non_manifold_length).abs() < 1e-6,
            "{}: non-manifold edges {nm_len} mm long",
            s.name
        );
        if s.name == "box_with_rib" {
            for &k in &nm {
                assert_eq!(t.count(k), 3);
                let [a, b] = t.edges[k].map(|n| corner(v, n));
                assert!(a.x == 40.0 && b.x == 40.0 && a.z == b.z && (a.z == 0.0 || a.z == 60.0));
            }
        }
    }

    fn check_elements(s: &Shape) {
        let v = &s.view;
        assert_eq!(v.elems.len(), s.cad_face.len(), "{}", s.name);
        assert_eq!(v.elems.len(), v.parts.len(), "{}", s.name);
        assert_eq!(v.elems.len(), v.kinds.len(), "{}", s.name);
        assert_eq!(
            v.elem_labels,
            (1..=v.elems.len() as u64).collect::<Vec<_>>()
        );
        assert_eq!(
            v.node_labels,
            (1..=v.positions.len() as u64).collect::<Vec<_>>()
        );
        for (e, f) in v.elems.iter().enumerate() {
            let c = f.corners();
            assert_eq!(c.len(), v.kinds[e].corners(), "{} element {e}", s.name);
            // Every corner triangle turns the same way as the element normal: no fold, no
            // zero area.
            let n = normal(v, e);
            for i in 0..c.len() {
                let (a, b, d) = (c[i], c[(i + 1) % c.len()], c[(i + c.len() - 1) % c.len()]);
                let cross = (corner(v, b) - corner(v, a)).cross(corner(v, d) - corner(v, a));
                assert!(cross.dot(n) > 1e-6, "{}: element {e} is degenerate", s.name);
                // No sliver either (the 2D mesher keeps 25°, but not at input angles).
                let angle = (corner(v, b) - corner(v, a))
                    .angle_between(corner(v, d) - corner(v, a))
                    .to_degrees();
                assert!(
                    angle > 15.0,
                    "{}: element {e} has a {angle}° corner",
                    s.name
                );
            }
        }
        // Each manifold mesh edge is run in opposite directions by its two elements.
        let t = EdgeTable::build(v);
        for k in (0..t.len()).filter(|&k| t.count(k) == 2) {
            let [a, b] = t.edges[k];
            let es = t.elements_of(k);
            let (f, g) = (&v.elems[es[0].0 as usize], &v.elems[es[1].0 as usize]);
            assert!(
                runs(f, a, b) != runs(g, a, b),
                "{}: elements {es:?} disagree on orientation",
                s.name
            );
        }
    }

    fn check_faces(s: &Shape) {
        let v = &s.view;
        let t = EdgeTable::build(v);
        assert!(s.cad_face.iter().all(|&f| (f as usize) < s.cad_faces.len()));
        for (f, cf) in s.cad_faces.iter().enumerate() {
            let f = f as u32;
            let mut elems = UnionFind::new(v.elems.len());
            let mut nodes = UnionFind::new(v.positions.len());
            let mut touched = vec![false; v.positions.len()];
            for k in 0..t.len() {
                let mine: Vec<u32> = t
                    .elements_of(k)
                    .iter()
                    .map(|e| e.0)
                    .filter(|&e| s.cad_face[e as usize] == f)
                    .collect();
                for w in mine.windows(2) {
                    elems.union(w[0], w[1]);
                }
                if mine.len() == 1 {
                    let [a, b] = t.edges[k];
                    nodes.union(a.0, b.0);
                    touched[a.idx()] = true;
                    touched[b.idx()] = true;
                }
            }
            let pieces = (0..v.elems.len() as u32)
                .filter(|&e| s.cad_face[e as usize] == f && elems.find(e) == e)
                .count();
            assert_eq!(pieces, 1, "{}: face {} in {pieces} pieces", s.name, cf.name);
            let loops = (0..v.positions.len() as u32)
                .filter(|&n| touched[n as usize] && nodes.find(n) == n)
                .count();
            assert_eq!(loops, cf.loops, "{}: loops of face {}", s.name, cf.name);
        }
    }

    fn check_edges(s: &Shape) {
        let d = dihedrals(s);
        // The face pairs that meet in the mesh are exactly the listed CAD edges.
        let meeting: Vec<[u32; 2]> = d.keys().copied().filter(|p| p[0] != p[1]).collect();
        let listed: Vec<[u32; 2]> = {
            let mut l: Vec<_> = s.cad_edges.iter().map(|e| e.faces).collect();
            l.sort_unstable();
            l
        };
        assert_eq!(meeting, listed, "{}", s.name);
        let inside = |f: u32| d.get(&[f, f]).map_or(0.0, |r| r.2);
        for e in &s.cad_edges {
            let (sum, len, max, _) = d[&e.faces];
            let mean = sum / len;
            if e.sharp {
                assert!(
                    (mean - e.dihedral_deg).abs() < 1.0,
                    "{}: edge {:?} bends {mean}°, documented {}°",
                    s.name,
                    e.faces,
                    e.dihedral_deg
                );
            } else {
                // Tangent: the mesh bends there by half a fillet row (a chord against the
                // tangent plane), never by a real angle.
                let bound = inside(e.faces[0]).max(inside(e.faces[1])) / 2.0;
                assert!(
                    max <= bound + 1e-9 && e.dihedral_deg == 0.0,
                    "{}: tangent edge {:?} bends {max}° > {bound}°",
                    s.name,
                    e.faces
                );
            }
        }
    }

    fn check_face_bends(s: &Shape) {
        let d = dihedrals(s);
        let sharpest_needed = s
            .cad_edges
            .iter()
            .filter(|e| e.sharp)
            .map(|e| e.dihedral_deg)
            .fold(f64::INFINITY, f64::min);
        for (f, cf) in s.cad_faces.iter().enumerate() {
            let f = f as u32;
            let max = d.get(&[f, f]).map_or(0.0, |r| r.2);
            assert!(
                max < sharpest_needed / 2.0,
                "{}: {} bends {max}°",
                s.name,
                cf.name
            );
            if s.name == "door_panel" {
                let limit = if cf.name.ends_with("wall") { 10.0 } else { 1.0 };
                assert!(max < limit, "door panel face {} bends {max}°", cf.name);
            }
        }
    }

    #[test]
    fn every_shape_is_conforming_with_the_documented_topology() {
        for s in all() {
            check_topology(&s);
        }
    }

    #[test]
    fn every_element_has_positive_area_and_the_orientation_is_consistent() {
        for s in all() {
            check_elements(&s);
        }
    }

    #[test]
    fn cad_faces_are_edge_connected_and_have_the_documented_loop_counts() {
        for s in all() {
            check_faces(&s);
        }
    }

    #[test]
    fn the_mesh_bends_across_each_cad_edge_by_its_documented_dihedral() {
        for s in all() {
            check_edges(&s);
        }
    }

    #[test]
    fn inside_a_cad_face_the_mesh_bends_much_less_than_across_its_sharp_edges() {
        for s in all() {
            check_face_bends(&s);
        }
    }

    #[test]
    fn the_door_panel_beads_are_45_degree_walls_8_high() {
        let s = door_panel(DEFAULT_DOOR_H).unwrap();
        for e in &s.cad_edges {
            assert!((e.dihedral_deg - 45.0).abs() < 2.0, "{e:?}");
        }
        for (e, f) in s.view.elems.iter().enumerate() {
            let face = s.cad_face[e];
            for &n in f.corners() {
                let p = s.view.positions[n.idx()];
                let rise = p.z - door_z(p.truncate());
                match face {
                    0 => assert!(rise.abs() < 1e-9, "panel node at {p} rises {rise}"),
                    2 | 4 => assert!((rise - 8.0).abs() < 1e-9, "top node at {p} rises {rise}"),
                    _ => assert!((-1e-9..=8.0 + 1e-9).contains(&rise), "wall node {p}"),
                }
            }
        }
    }

    #[test]
    fn elements_are_about_h_in_size() {
        for (s, h) in [
            (plate_with_holes(4.0).unwrap(), 4.0),
            (door_panel(20.0).unwrap(), 20.0),
            (hat_section(3.0).unwrap(), 3.0),
            (closed_box(7.0).unwrap(), 7.0),
        ] {
            // Door: the panel face only (the bead corners and 8 mm walls are finer on purpose).
            let t = EdgeTable::build(&s.view);
            let mut len: Vec<f64> = (0..t.len())
                .filter(|&k| {
                    t.elements_of(k)
                        .iter()
                        .all(|e| s.cad_face[e.0 as usize] == 0)
                })
                .map(|k| edge_length(&s.view, &t, k))
                .collect();
            len.sort_by(f64::total_cmp);
            let (median, max) = (len[len.len() / 2], len[len.len() - 1]);
            assert!(
                median > 0.6 * h && median <= 1.1 * h && max <= 2.0 * h,
                "{}: median edge {median}, longest {max} for h {h}",
                s.name
            );
        }
    }

    #[test]
    fn the_l_bracket_bends_by_the_asked_angle() {
        for angle_deg in [30.0, 60.0, 135.0] {
            let sharp = LBracketOptions {
                radius: 0.0,
                angle_deg,
                ..Default::default()
            };
            let s = l_bracket(sharp).unwrap();
            assert_eq!(s.cad_faces.len(), 2);
            let (sum, len, _, n) = dihedrals(&s)[&[0, 1]];
            assert_eq!(n, segments(60.0, DEFAULT_H));
            assert!((sum / len - angle_deg).abs() < 1e-6);
            let fillet = LBracketOptions {
                radius: 20.0,
                rows: 6,
                angle_deg,
                ..sharp
            };
            let s = l_bracket(fillet).unwrap();
            assert_eq!(s.cad_faces.len(), 3);
            // Across the whole fillet the normals turn by the bend angle: 6 rows of chords,
            // half a step at each tangent edge.
            let d = dihedrals(&s);
            let step = d[&[1, 1]].2;
            assert!((step - angle_deg / 6.0).abs() < 1e-6, "{step}");
            for tangent in [[0, 1], [1, 2]] {
                assert!(
                    (d[&tangent].2 - angle_deg / 12.0).abs() < 1e-6,
                    "{tangent:?}"
                );
            }
        }
    }

    #[test]
    fn the_invariants_hold_at_other_element_sizes() {
        let bracket = |h, radius| LBracketOptions {
            h,
            radius,
            ..Default::default()
        };
        let shapes = [
            plate_with_holes(2.5),
            plate_with_holes(12.0),
            l_bracket(bracket(2.0, 0.0)),
            l_bracket(bracket(17.0, 10.0)),
            hat_section(11.0),
            box_with_rib(3.0),
            box_with_rib(25.0),
            tube(2.0),
            tube(40.0),
            closed_box(3.0),
            closed_box(60.0),
            door_panel(7.0),
            door_panel(25.0),
        ];
        for s in shapes {
            let s = s.unwrap();
            check_topology(&s);
            check_elements(&s);
            check_faces(&s);
            check_edges(&s);
            check_face_bends(&s);
        }
    }

    #[test]
    fn the_generators_are_deterministic() {
        for (a, b) in all().iter().zip(all()) {
            assert_eq!(a.view.positions, b.view.positions, "{}", a.name);
            assert_eq!(a.view.elems, b.view.elems, "{}", a.name);
            assert_eq!(a.cad_face, b.cad_face, "{}", a.name);
        }
    }

    #[test]
    fn the_box_rib_is_part_2_and_the_box_part_1() {
        let s = box_with_rib(DEFAULT_H).unwrap();
        for (e, &f) in s.cad_face.iter().enumerate() {
            assert_eq!(s.view.parts[e], if f == 6 { 2 } else { 1 });
        }
        assert!(s.cad_face.contains(&6));
    }

    #[test]
    fn bad_options_are_refused_with_an_error_naming_the_option() {
        for h in [0.0, -1.0, f64::NAN, f64::INFINITY, 1e-4] {
            for r in [
                plate_with_holes(h),
                hat_section(h),
                box_with_rib(h),
                tube(h),
                closed_box(h),
                door_panel(h),
                l_bracket(LBracketOptions {
                    h,
                    ..Default::default()
                }),
            ] {
                let err = r.unwrap_err();
                assert!(matches!(err, ShapeError::ElementSize { .. }), "{err}");
                assert!(err.to_string().contains("element size h"), "{err}");
            }
        }
        let bad = [
            (
                "radius",
                LBracketOptions {
                    radius: -1.0,
                    ..Default::default()
                },
            ),
            (
                "radius",
                LBracketOptions {
                    radius: f64::NAN,
                    ..Default::default()
                },
            ),
            (
                "rows",
                LBracketOptions {
                    rows: 0,
                    ..Default::default()
                },
            ),
            (
                "rows",
                LBracketOptions {
                    rows: usize::MAX,
                    ..Default::default()
                },
            ),
            (
                "angle_deg",
                LBracketOptions {
                    angle_deg: 180.0,
                    ..Default::default()
                },
            ),
            (
                "angle_deg",
                LBracketOptions {
                    angle_deg: 0.0,
                    ..Default::default()
                },
            ),
        ];
        for (name, o) in bad {
            let err = l_bracket(o).unwrap_err();
            assert!(err.to_string().contains(name), "{err}");
        }
        // A huge h still gives a valid (coarse) mesh.
        assert!(door_panel(1e6).is_ok() && plate_with_holes(1e6).is_ok() && tube(1e6).is_ok());
    }
}
