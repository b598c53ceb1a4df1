//! The unknowns of a calibration problem: one list, each with its name, unit and kind.
//!
//! Layout: the model's parameters in their flat order ([`crate::model`]), then one length offset
//! per ball-bar when bar offsets are identified. Adding a kind of unknown means adding a variant
//! to [`UnknownKind`] (its name and unit here) and its derivative in the residual
//! ([`crate::measure::problem::Problem::evaluate_rows`]); everything else (the free set, the
//! identifiability analysis, the solver, the covariance, the reports) reads this list.

use serde::Serialize;

use crate::measure::fixture::Fixture;
use crate::measure::stations::Stations;
use crate::model::{FreeSet, Model, ParamKind, Unit};

/// What an unknown stands for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum UnknownKind {
    /// A model parameter (link geometry or joint offset/scale).
    Model(ParamKind),
    /// The length offset (mm) of ball-bar `bar`: true length = reading + offset.
    BarOffset { bar: usize },
    /// Component `axis` (x, y, z mm, then rotation vector x, y, z deg) of station `station`'s
    /// frame ([`crate::measure::stations`]).
    StationFrame { station: usize, axis: usize },
    /// Coordinate `axis` (mm) of chuck `chuck`, in its station's frame.
    Chuck { chuck: usize, axis: usize },
    /// Coordinate `axis` (mm) of sphere (tool ball) `sphere`, in the end-point frame.
    Sphere { sphere: usize, axis: usize },
    /// Coordinate `axis` (mm) of socket `socket` ([`Stations::sockets`] index), in its
    /// station's frame.
    Socket { socket: usize, axis: usize },
}

/// One unknown: its kind, stable name (`L3.x`, `J2.offset`, `bar460.offset`) and unit.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Unknown {
    #[serde(skip)]
    pub kind: UnknownKind,
    pub name: String,
    pub unit: Unit,
}

impl Unknown {
    /// Unknown `i` of `model` on `fixture` (past the model's parameters: bar offsets, in the
    /// fixture's bar order). The one place where unknowns get their names and units.
    pub fn of(model: &Model, fixture: &Fixture, i: usize) -> Unknown {
        let n_model = model.n_params();
        if i < n_model {
            return Unknown {
                kind: UnknownKind::Model(model.kind(i)),
                // Link rotations are chart coordinates (model::chart): L3.rz, not L3.alpha.
                name: crate::model::chart::unknown_name(model, i),
                unit: model.param_unit(i),
            };
        }
        let bar = i - n_model;
        Unknown {
            kind: UnknownKind::BarOffset { bar },
            name: format!("{}.offset", fixture.bars[bar].name),
            unit: Unit::Mm,
        }
    }
}

/// The unknowns of one problem, in flat order.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Unknowns {
    list: Vec<Unknown>,
    n_model: usize,
}

/// A name given by the user that is not one of the unknowns.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error(
    "{field}: unknown parameter {name:?} (names look like L3.x, L2.rz (or L2.alpha), J2.offset, J6.scale, bar460.offset)"
)]
pub struct UnknownName {
    pub field: &'static str,
    pub name: String,
}

impl Unknowns {
    /// The unknowns of `model` on `fixture`: the model's parameters, then one offset per bar when
    /// `bar_offsets` is set.
    pub fn new(model: &Model, fixture: &Fixture, bar_offsets: bool) -> Unknowns {
        Unknowns::with_stations(model, fixture, bar_offsets, None)
    }

    /// [`Unknowns::new`] followed by the unknowns of `stations`, in their column order.
    pub fn with_stations(
        model: &Model,
        fixture: &Fixture,
        bar_offsets: bool,
        stations: Option<&Stations>,
    ) -> Unknowns {
        let n = model.n_params() + if bar_offsets { fixture.bars.len() } else { 0 };
        let mut list: Vec<Unknown> = (0..n).map(|i| Unknown::of(model, fixture, i)).collect();
        if let Some(st) = stations {
            list.extend(station_unknowns(st));
        }
        Unknowns {
            list,
            n_model: model.n_params(),
        }
    }

    pub fn len(&self) -> usize {
        self.list.len()
    }
    pub fn is_empty(&self) -> bool {
        self.list.is_empty()
    }
    /// The first `n_model()` unknowns are the model's parameters.
    pub fn n_model(&self) -> usize {
        self.n_model
    }
    pub fn get(&self, i: usize) -> &Unknown {
        &self.list[i]
    }
    pub fn iter(&self) -> impl Iterator<Item = &Unknown> {
        self.list.iter()
    }
    pub fn name(&self, i: usize) -> &str {
        &self.list[i].name
    }
    pub fn unit(&self, i: usize) -> Unit {
        self.list[i].unit
    }
    pub fn names(&self) -> Vec<String> {
        self.list.iter().map(|u| u.name.clone()).collect()
    }
    /// Flat index of the unknown named `name` (`L3.alpha`, `L3.beta`, `L3.gamma` name the
    /// chart's `L3.rz`, `L3.ry`, `L3.rx`).
    pub fn find(&self, name: &str) -> Option<usize> {
        let name = crate::model::chart::canonical_name(name);
        self.list.iter().position(|u| u.name == name)
    }
    /// Flat indices of `names`, in order; `field` names the option in the error.
    pub fn resolve(
        &self,
        field: &'static str,
        names: &[String],
    ) -> Result<Vec<usize>, UnknownName> {
        names
            .iter()
            .map(|n| {
                self.find(n).ok_or_else(|| UnknownName {
                    field,
                    name: n.clone(),
                })
            })
            .collect()
    }
    /// The declared free set: the model file's fixed parameters held, everything else free.
    pub fn declared_free(&self, model: &Model) -> FreeSet {
        model.free_set().resized(self.len())
    }
    /// The free set with `names` fixed on top of `base`.
    pub fn fixing(
        &self,
        base: &FreeSet,
        field: &'static str,
        names: &[String],
    ) -> Result<FreeSet, UnknownName> {
        let mut s = base.clone();
        for i in self.resolve(field, names)? {
            s.fix(i);
        }
        Ok(s)
    }
    /// Names of the fixed unknowns of `set`.
    pub fn fixed_names(&self, set: &FreeSet) -> Vec<String> {
        set.fixed_indices()
            .into_iter()
            .map(|i| self.list[i].name.clone())
            .collect()
    }
}

/// The unknowns of `stations` in their column order, with names and units.
fn station_unknowns(st: &Stations) -> Vec<Unknown> {
    let mut out = Vec::with_capacity(st.n_unknowns());
    for (station, s) in st.stations().iter().enumerate().filter(|s| s.1.unknown) {
        for (axis, a) in crate::measure::stations::AXIS_NAMES.iter().enumerate() {
            out.push(Unknown {
                kind: UnknownKind::StationFrame { station, axis },
                name: format!("station.{}.{a}", s.name),
                unit: if axis >= 3 { Unit::Deg } else { Unit::Mm },
            });
        }
    }
    let point = |out: &mut Vec<Unknown>, prefix: String, kind: &dyn Fn(usize) -> UnknownKind| {
        for (axis, a) in crate::measure::stations::AXIS_NAMES[..3].iter().enumerate() {
            out.push(Unknown {
                kind: kind(axis),
                name: format!("{prefix}.{a}"),
                unit: Unit::Mm,
            });
        }
    };
    for (chuck, _) in st.chucks_unknown().iter().enumerate().filter(|x| *x.1) {
        point(&mut out, format!("chuck{}", chuck + 1), &|axis| {
            UnknownKind::Chuck { chuck, axis }
        });
    }
    for (sphere, _) in st.spheres_unknown().iter().enumerate().filter(|x| *x.1) {
        point(&mut out, format!("sphere{}", sphere + 1), &|axis| {
            UnknownKind::Sphere { sphere, axis }
        });
    }
    for (socket, s) in st.sockets().iter().enumerate().filter(|s| s.1.unknown) {
        let prefix = format!("{}.socket{}", st.stations()[s.station].name, s.id);
        point(&mut out, prefix, &|axis| UnknownKind::Socket {
            socket,
            axis,
        });
    }
    out
}
