//! numpy arrays in: shape and finiteness checked with messages naming the argument, the row and
//! the column; float64 C-contiguous arrays are read in place, anything else converted once.

use std::borrow::Cow;

use numpy::{AllowTypeChange, PyArrayLikeDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;

use crate::KincalError;

/// A checked `(n, cols)` array (or `(n,)` when `cols` is `None`) of finite float64 values.
pub struct Rows<'py> {
    array: PyArrayLikeDyn<'py, f64, AllowTypeChange>,
    pub n: usize,
    pub cols: usize,
}

fn shape_text(shape: &[usize]) -> String {
    let parts: Vec<String> = shape.iter().map(usize::to_string).collect();
    if parts.len() == 1 {
        format!("({},)", parts[0])
    } else {
        format!("({})", parts.join(", "))
    }
}

impl<'py> Rows<'py> {
    /// `what` names the argument and its unit in messages (`"joints (deg)"`).
    pub fn new(
        obj: &Bound<'py, PyAny>,
        name: &str,
        cols: Option<usize>,
        what: &str,
    ) -> PyResult<Rows<'py>> {
        let array: PyArrayLikeDyn<'py, f64, AllowTypeChange> = obj.extract().map_err(|e| {
            KincalError::new_err(format!("{name}: not an array of numbers ({what}): {e}"))
        })?;
        let shape = array.shape().to_vec();
        let (n, c) = match (cols, shape.as_slice()) {
            (Some(c), &[n, k]) if k == c => (n, c),
            (None, &[n]) => (n, 1),
            _ => {
                let want = match cols {
                    Some(c) => format!("(n, {c})"),
                    None => "(n,)".to_string(),
                };
                return Err(KincalError::new_err(format!(
                    "{name}: expected shape {want} ({what}), got {}",
                    shape_text(&shape)
                )));
            }
        };
        let rows = Rows { array, n, cols: c };
        // Row-major position of the first bad value, read on the slice (fast) not by index.
        if let Some((k, v)) = rows
            .values()
            .iter()
            .enumerate()
            .find(|(_, v)| !v.is_finite())
        {
            let at = match cols {
                Some(_) => format!("{}, {}", k / c, k % c),
                None => k.to_string(),
            };
            return Err(KincalError::new_err(format!(
                "{name}[{at}] = {v}: every value must be a finite number ({what})"
            )));
        }
        Ok(rows)
    }

    /// The values row-major: the array's own memory when it is float64 and C-contiguous.
    pub fn values(&self) -> Cow<'_, [f64]> {
        // `as_slice` also accepts Fortran order, whose memory is column by column.
        match self.array.as_slice() {
            Ok(s) if self.array.is_c_contiguous() => Cow::Borrowed(s),
            _ => Cow::Owned(self.array.as_array().iter().copied().collect()),
        }
    }
}

/// A per-reading integer: one value for every reading, or an `(n,)` array.
pub fn ids(obj: Option<&Bound<'_, PyAny>>, name: &str, n: usize) -> PyResult<Option<Vec<i64>>> {
    let Some(obj) = obj else { return Ok(None) };
    if let Ok(v) = obj.extract::<i64>() {
        return Ok(Some(vec![v; n]));
    }
    let rows = Rows::new(obj, name, None, "integers")?;
    if rows.n != n {
        return Err(KincalError::new_err(format!(
            "{name}: {} values for {n} readings",
            rows.n
        )));
    }
    let values = rows.values();
    if let Some((i, v)) = values.iter().enumerate().find(|(_, v)| v.fract() != 0.0) {
        return Err(KincalError::new_err(format!(
            "{name}[{i}] = {v}: want a whole number"
        )));
    }
    Ok(Some(values.iter().map(|&v| v as i64).collect()))
}
