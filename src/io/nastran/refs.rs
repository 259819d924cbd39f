//! The node-reference table: for each card that names nodes (connectors, rigid elements,
//! beams, masses, loads, constraints, sets), which data fields are node ids.
//!
//! Field indices are 0-based data fields: 0 is field 2 of the first line, 8 is field 2 of the
//! first continuation, and so on.

use super::fields::{parse_int, trim};
use super::{Card, Reader};
use crate::error::ReadError;
use crate::model::{ElemRefs, ElemRule, NodeRefs, RawRef};

/// Which fields of a card are node ids.
#[derive(Clone, Copy, Debug)]
pub enum Nodes {
    /// No nodes (SPCADD, MPCADD): the card is still recorded.
    None,
    /// These fields; blank or 0 skipped.
    At(&'static [usize]),
    /// These fields, plus the orientation node G0 in the given field when it is an integer and
    /// the two fields after it are blank (CBAR, CBEAM, CBUSH, CGAP).
    Oriented(&'static [usize], usize),
    /// Fields whose index modulo 8 is in the set, on every line (MPC, RBE1).
    EveryLine(&'static [usize]),
    /// Every field from this one on, `THRU` ranges expanded, stopping at the first real or word
    /// (RBE2's ALPHA, SET1's SKIN is skipped).
    List(usize),
    /// `List` after the fixed fields.
    AtThenList(&'static [usize], usize),
    /// Even fields (ASET, SUPORT: ID, C pairs).
    Even,
    /// Odd fields (SUPORT1, TEMP: SID then ID, value pairs).
    Odd,
    /// RBE3: REFGRID, then weight / component / grids groups, then `UM` GM/CM pairs.
    Rbe3,
    /// RSPLINE: G1, then G, C pairs.
    Rspline,
    /// SET3 with DES = GRID (or POINT): the list from field 3.
    Set3,
    /// PLOAD4: G1 and G3 unless the THRU form.
    Pload4,
    /// CWELD: GS, GA, GB, and the GRIDID lists.
    Cweld,
    /// RSSCON: ES1 EA1 EB1 ES2 EA2 EB2 are grids when TYPE = GRID (element ids for ELEM).
    Rsscon,
}

/// One table row.
#[derive(Clone, Copy, Debug)]
pub struct Spec {
    pub nodes: Nodes,
    /// The field holding the card's own id (EID / SID).
    pub id: Option<usize>,
    pub connector: bool,
    pub element: bool,
}

const fn el(nodes: Nodes, connector: bool) -> Spec {
    Spec {
        nodes,
        id: Some(0),
        connector,
        element: true,
    }
}
const fn set(nodes: Nodes) -> Spec {
    Spec {
        nodes,
        id: Some(0),
        connector: false,
        element: false,
    }
}
const fn noid(nodes: Nodes) -> Spec {
    Spec {
        nodes,
        id: None,
        connector: false,
        element: false,
    }
}

/// The table row for a card name (upper case), if it names nodes.
pub fn spec(name: &[u8]) -> Option<Spec> {
    use Nodes::*;
    Some(match name {
        b"RBE2" => el(AtThenList(&[1], 3), true),
        b"RBE3" => el(Rbe3, true),
        b"RBAR" | b"RBAR1" | b"RROD" => el(At(&[1, 2]), true),
        b"RTRPLT" | b"RTRPLT1" => el(At(&[1, 2, 3]), true),
        b"RBE1" => el(EveryLine(&[1, 3, 5]), true),
        b"RSPLINE" => el(Rspline, true),
        b"CBUSH" | b"CGAP" => el(Oriented(&[2, 3], 4), true),
        b"CBUSH1D" | b"CBUSH2D" => el(At(&[2, 3]), true),
        b"CWELD" => el(Cweld, true),
        b"CFAST" => el(At(&[5, 6, 7]), true),
        // CSEAM EID PID SMLN CTYPE IDAS IDBS IDAE IDBE / GS GE: the grids are on the
        // continuation (IDAS..IDBE are shell element or property ids).
        b"CSEAM" => el(At(&[8, 9]), true),
        b"RJOINT" => el(At(&[1, 2]), true),
        b"RSSCON" => el(Rsscon, true),
        b"PLOTEL" => el(At(&[1, 2]), false),
        b"CELAS1" | b"CELAS2" | b"CDAMP1" | b"CDAMP2" => el(At(&[2, 4]), true),
        b"CELAS3" | b"CELAS4" | b"CDAMP3" | b"CDAMP4" => el(At(&[2, 3]), true),
        b"CMASS1" | b"CMASS2" => el(At(&[2, 4]), false),
        b"CMASS3" | b"CMASS4" => el(At(&[2, 3]), false),
        b"CBAR" | b"CBEAM" => el(Oriented(&[2, 3], 4), false),
        b"CROD" | b"CTUBE" | b"CVISC" => el(At(&[2, 3]), false),
        b"CONROD" => el(At(&[1, 2]), false),
        b"CONM1" | b"CONM2" => el(At(&[1]), false),
        b"CSHEAR" => el(At(&[2, 3, 4, 5]), false),
        b"CHEXA" | b"CTETRA" | b"CPENTA" | b"CPYRAM" => el(List(2), false),
        b"SPC" | b"SPCD" => set(At(&[1, 4])),
        b"SPC1" => set(List(2)),
        b"SPCADD" | b"MPCADD" => set(None),
        b"MPC" => set(EveryLine(&[1, 4])),
        b"FORCE" | b"MOMENT" => set(At(&[1])),
        b"FORCE1" | b"MOMENT1" => set(At(&[1, 3, 4])),
        b"FORCE2" | b"MOMENT2" => set(At(&[1, 3, 4, 5, 6])),
        b"PLOAD4" => set(Pload4),
        // element lists only (see `elements`)
        b"PLOAD2" | b"BSURF" => set(None),
        b"PLOAD" => set(At(&[2, 3, 4, 5])),
        b"DAREA" => set(At(&[1, 4])),
        b"RFORCE" => set(At(&[1])),
        b"SET1" => set(List(1)),
        b"SET3" => set(Set3),
        b"ASET" | b"BSET" | b"CSET" | b"QSET" | b"OMIT" | b"SUPORT" => noid(Even),
        b"ASET1" | b"BSET1" | b"CSET1" | b"QSET1" | b"OMIT1" => noid(List(1)),
        b"SUPORT1" => set(Odd),
        b"TEMP" => set(Odd),
        _ => return Option::None,
    })
}

/// Cards the reader knows and deliberately does not interpret (no diagnostic).
pub fn is_known_other(name: &[u8]) -> bool {
    matches!(
        name,
        b"PARAM"
            | b"MAT1"
            | b"MAT2"
            | b"MAT8"
            | b"MAT9"
            | b"MATT1"
            | b"PBUSH"
            | b"PBUSH1D"
            | b"PBAR"
            | b"PBARL"
            | b"PBEAM"
            | b"PBEAML"
            | b"PROD"
            | b"PELAS"
            | b"PDAMP"
            | b"PGAP"
            | b"PWELD"
            | b"PFAST"
            | b"PSOLID"
            | b"PMASS"
            | b"PSHEAR"
            | b"EIGRL"
            | b"EIGR"
            | b"LOAD"
            | b"GRAV"
            | b"DLOAD"
            | b"TABLED1"
            | b"TABLEM1"
            | b"NLPARM"
            | b"TSTEP"
    )
}

/// Read a reference card by its table row.
pub(super) fn read(r: &Reader, c: &Card, s: Spec) -> Result<RawRef, ReadError> {
    let id = match s.id {
        Some(i) if s.element => Some(r.id(c, i, "EID")?),
        Some(i) => parse_int(c.f(i)).filter(|v| *v >= 0).map(|v| v as u64),
        Option::None => Option::None,
    };
    let mut nodes: Vec<u64> = Vec::new();
    let n = c.fields.len();
    let push_at = |nodes: &mut Vec<u64>, i: usize| -> Result<(), ReadError> {
        if let Some(v) = r.opt_uint(c, i, "")? {
            if v > 0 {
                nodes.push(v);
            }
        }
        Ok(())
    };
    match s.nodes {
        Nodes::None => {}
        Nodes::At(at) => {
            for &i in at {
                push_at(&mut nodes, i)?;
            }
        }
        Nodes::Oriented(at, g0) => {
            for &i in at {
                push_at(&mut nodes, i)?;
            }
            if c.f(g0 + 1).is_empty() && c.f(g0 + 2).is_empty() {
                if let Some(v) = parse_int(c.f(g0)).filter(|v| *v > 0) {
                    nodes.push(v as u64);
                }
            }
        }
        Nodes::EveryLine(m) => {
            for i in 0..n {
                if m.contains(&(i % 8)) && parse_int(c.f(i)).is_some() {
                    push_at(&mut nodes, i)?;
                }
            }
        }
        Nodes::List(from) => list(r, c, from, &mut nodes)?,
        Nodes::AtThenList(at, from) => {
            for &i in at {
                push_at(&mut nodes, i)?;
            }
            list(r, c, from, &mut nodes)?;
        }
        Nodes::Even | Nodes::Odd => {
            let first = usize::from(matches!(s.nodes, Nodes::Odd));
            for i in (first..n).step_by(2) {
                if parse_int(c.f(i)).is_some() {
                    push_at(&mut nodes, i)?;
                }
            }
        }
        Nodes::Rbe3 => rbe3(r, c, &mut nodes)?,
        Nodes::Rspline => {
            push_at(&mut nodes, 2)?;
            for i in (3..n).step_by(2) {
                if parse_int(c.f(i)).is_some() {
                    push_at(&mut nodes, i)?;
                }
            }
        }
        Nodes::Set3 => {
            let des = trim(c.f(1));
            if des.eq_ignore_ascii_case(b"GRID") || des.eq_ignore_ascii_case(b"POINT") {
                list(r, c, 2, &mut nodes)?;
            }
        }
        Nodes::Pload4 => {
            if !trim(c.f(6)).eq_ignore_ascii_case(b"THRU") {
                push_at(&mut nodes, 6)?;
                push_at(&mut nodes, 7)?;
            }
        }
        Nodes::Cweld => {
            for i in [2, 4, 5] {
                if parse_int(c.f(i)).is_some() {
                    push_at(&mut nodes, i)?;
                }
            }
            if trim(c.f(3)).eq_ignore_ascii_case(b"GRIDID") {
                for i in 8..24 {
                    push_at(&mut nodes, i)?;
                }
            }
        }
        Nodes::Rsscon => {
            if trim(c.f(1)).eq_ignore_ascii_case(b"GRID") {
                for i in 2..8 {
                    push_at(&mut nodes, i)?;
                }
            }
        }
    }
    Ok(RawRef {
        refs: NodeRefs {
            card: c.name_str(),
            id,
            nodes,
        },
        connector: s.connector,
        span: c.span(),
        element_like: s.element,
        elems: elements(r, c)?,
    })
}

/// The shell element ids a card names, and how it follows a remesh:
/// - `PLOAD4 SID EID P1..P4`: [`ElemRule::Each`]; its `EID THRU EID2` form is
///   [`ElemRule::Fixed`] (new labels would not fill the range);
/// - `PLOAD2 SID P EID1 ...` and `SET3 SID ELEM ID1 ...` (`THRU` expanded): [`ElemRule::List`];
/// - `BSURF ID EID1 ...`: [`ElemRule::List`], or [`ElemRule::Fixed`] with a `BY` step;
/// - connectors attached to given shells, [`ElemRule::Fixed`]: `CWELD` of type `ELEMID` /
///   `ELPAT` (SHIDA, SHIDB), `CFAST` of type `ELEM` (IDA, IDB), `CSEAM` of type `ELEM` (IDAS..IDBE),
///   `RSSCON` of type `ELEM` (the shells ES1, ES2).
fn elements(r: &Reader, c: &Card) -> Result<Option<ElemRefs>, ReadError> {
    let name = c.name_str();
    let word = |i: usize, w: &[u8]| trim(c.f(i)).eq_ignore_ascii_case(w);
    let ids = |at: &[usize]| -> Vec<u64> {
        at.iter()
            .filter_map(|&i| parse_int(c.f(i)).filter(|v| *v > 0).map(|v| v as u64))
            .collect()
    };
    let mut elements = Vec::new();
    let rule = match name.as_str() {
        "PLOAD4" if word(6, b"THRU") => {
            match (
                parse_int(c.f(1)).filter(|v| *v > 0),
                parse_int(c.f(7)).filter(|v| *v > 0),
            ) {
                (Some(a), Some(b)) if b >= a && (b - a) as u64 <= super::MAX_THRU_RANGE => {
                    elements.extend(a as u64..=b as u64);
                }
                _ => {
                    return Err(r.field_err(
                        c,
                        7,
                        "EID2",
                        "an element id after THRU not smaller than EID",
                    ))
                }
            }
            ElemRule::Fixed
        }
        "PLOAD4" => {
            elements = ids(&[1]);
            ElemRule::Each
        }
        "PLOAD2" => {
            list(r, c, 2, &mut elements)?;
            ElemRule::List
        }
        "SET3" if word(1, b"ELEM") => {
            list(r, c, 2, &mut elements)?;
            ElemRule::List
        }
        "BSURF" => {
            if (1..c.fields.len()).any(|i| word(i, b"BY")) {
                bsurf_by(c, &mut elements);
                ElemRule::Fixed
            } else {
                list(r, c, 1, &mut elements)?;
                ElemRule::List
            }
        }
        "CWELD" if word(3, b"ELEMID") || word(3, b"ELPAT") => {
            elements = ids(&[8, 9]);
            ElemRule::Fixed
        }
        "CFAST" if word(2, b"ELEM") => {
            elements = ids(&[3, 4]);
            ElemRule::Fixed
        }
        "CSEAM" if word(3, b"ELEM") => {
            elements = ids(&[4, 5, 6, 7]);
            ElemRule::Fixed
        }
        "RSSCON" if word(1, b"ELEM") => {
            elements = ids(&[2, 5]);
            ElemRule::Fixed
        }
        _ => return Ok(Option::None),
    };
    Ok(Some(ElemRefs { elements, rule }))
}

/// `BSURF` with `a THRU b BY s` ranges: the ids it names (ranges capped at
/// [`super::MAX_THRU_RANGE`] members; the card is [`ElemRule::Fixed`], so the ids only need to
/// find the patch's elements).
fn bsurf_by(c: &Card, out: &mut Vec<u64>) {
    let vals: Vec<&[u8]> = (1..c.fields.len())
        .map(|i| trim(c.f(i)))
        .filter(|t| !t.is_empty())
        .collect();
    let mut k = 0;
    while k < vals.len() {
        let Some(a) = parse_int(vals[k]).filter(|v| *v > 0) else {
            k += 1;
            continue;
        };
        if vals
            .get(k + 1)
            .is_some_and(|t| t.eq_ignore_ascii_case(b"THRU"))
        {
            let b = vals.get(k + 2).and_then(|t| parse_int(t)).unwrap_or(a);
            let (step, next) = if vals
                .get(k + 3)
                .is_some_and(|t| t.eq_ignore_ascii_case(b"BY"))
            {
                (
                    vals.get(k + 4)
                        .and_then(|t| parse_int(t))
                        .unwrap_or(1)
                        .max(1),
                    k + 5,
                )
            } else {
                (1, k + 3)
            };
            let mut v = a;
            while v <= b && ((v - a) / step) as u64 <= super::MAX_THRU_RANGE {
                out.push(v as u64);
                v += step;
            }
            k = next;
        } else {
            out.push(a as u64);
            k += 1;
        }
    }
}

/// Integers from field `from` on, `THRU` ranges expanded; blanks and `SKIN` skipped; stops at
/// the first real or other word.
fn list(r: &Reader, c: &Card, from: usize, nodes: &mut Vec<u64>) -> Result<(), ReadError> {
    let n = c.fields.len();
    let mut i = from;
    while i < n {
        let t = trim(c.f(i));
        if t.is_empty() || t.eq_ignore_ascii_case(b"SKIN") {
            i += 1;
            continue;
        }
        if t.eq_ignore_ascii_case(b"THRU") {
            let lo = nodes.last().copied();
            let mut j = i + 1;
            while j < n && c.f(j).is_empty() {
                j += 1;
            }
            let hi = parse_int(c.f(j)).filter(|v| *v > 0).map(|v| v as u64);
            match (lo, hi) {
                (Some(lo), Some(hi)) if hi >= lo && hi - lo <= super::MAX_THRU_RANGE => {
                    let total = r.thru_total.get() + (hi - lo);
                    if total > super::MAX_THRU_TOTAL {
                        return Err(r.card_err(
                            c,
                            format!("THRU ranges of the deck expand to more than {} ids; the deck looks corrupted", super::MAX_THRU_TOTAL),
                        ));
                    }
                    r.thru_total.set(total);
                    nodes.extend(lo + 1..=hi);
                }
                (Some(lo), Some(hi)) if hi >= lo => {
                    return Err(r.card_err(
                        c,
                        format!(
                            "THRU range {lo} THRU {hi} is longer than {} ids",
                            super::MAX_THRU_RANGE
                        ),
                    ))
                }
                _ => {
                    return Err(r.field_err(
                        c,
                        j,
                        "THRU end",
                        "an id after THRU not smaller than the one before THRU",
                    ))
                }
            }
            i = j + 1;
            continue;
        }
        match parse_int(t) {
            Some(v) if v > 0 => nodes.push(v as u64),
            Some(_) => return Err(r.field_err(c, i, "", "a positive node id")),
            // A real (RBE2's ALPHA) or a word ends the list.
            Option::None => break,
        }
        i += 1;
    }
    Ok(())
}

/// RBE3: `EID blank REFGRID REFC WT1 C1 G1,1 ... WT2 C2 G2,1 ... UM GM1 CM1 ... ALPHA a`.
fn rbe3(r: &Reader, c: &Card, nodes: &mut Vec<u64>) -> Result<(), ReadError> {
    if let Some(v) = r.opt_uint(c, 2, "REFGRID")? {
        nodes.push(v);
    }
    let n = c.fields.len();
    let mut i = 4;
    let mut um = false;
    let mut expect_c = false;
    let mut um_pos = 0usize;
    while i < n {
        let t = trim(c.f(i));
        if t.is_empty() {
            i += 1;
            continue;
        }
        if t.eq_ignore_ascii_case(b"UM") {
            um = true;
            um_pos = 0;
            i += 1;
            continue;
        }
        if t.eq_ignore_ascii_case(b"ALPHA") || t.eq_ignore_ascii_case(b"TREF") {
            break;
        }
        if um {
            if um_pos.is_multiple_of(2) {
                if let Some(v) = parse_int(t).filter(|v| *v > 0) {
                    nodes.push(v as u64);
                }
            }
            um_pos += 1;
        } else if parse_int(t).is_none() {
            // A weight: the next field is the component code.
            expect_c = true;
        } else if expect_c {
            expect_c = false;
        } else if let Some(v) = parse_int(t).filter(|v| *v > 0) {
            nodes.push(v as u64);
        }
        i += 1;
    }
    Ok(())
}
