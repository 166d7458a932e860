//! Python values into the core's types, each rejection an [`Error`] naming the field: numbers,
//! counts, ranges, seeds, reset options, action arrays and scenario documents (through
//! `pythonize`, the one bridge between Python objects and serde, both ways).

use numpy::{PyArrayDescrMethods, PyArrayDyn, PyArrayMethods, PyUntypedArray, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyBytes, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};

use crate::batch::Batch;
use crate::env::ResetOptions;
use crate::error::{Domain, Error};
use crate::scenario::{nesting_error, ValidScenario, MAX_NESTING};

/// Most values (dict entries, list items, numbers) a scenario dict may hold.
pub const MAX_DOC_NODES: usize = 100_000;

/// `repr(obj)`, cut short: what an error message shows of a value.
pub(crate) fn show(obj: &Bound<'_, PyAny>) -> String {
    let r = obj
        .repr()
        .map(|r| r.to_string())
        .unwrap_or_else(|_| "<unprintable>".into());
    if r.chars().count() > 60 {
        format!("{}...", r.chars().take(57).collect::<String>())
    } else {
        r
    }
}

fn is_text_or_bool(obj: &Bound<'_, PyAny>) -> bool {
    obj.is_instance_of::<PyBool>()
        || obj.is_instance_of::<PyString>()
        || obj.is_instance_of::<PyBytes>()
        || obj.get_type().name().is_ok_and(|n| n == "bool" || n == "bool_")
}

/// A real number (int, float or numpy scalar; not a bool or text), else an `Error::Invalid` of
/// `domain` naming `field` with `allowed`. Its range is the caller's to check.
pub(crate) fn number(obj: &Bound<'_, PyAny>, domain: Domain, field: &str, allowed: &str) -> Result<f64, Error> {
    let bad = || Error::invalid(domain, field, show(obj), allowed);
    if is_text_or_bool(obj) {
        return Err(bad());
    }
    // An int beyond f64's range is refused here rather than raising OverflowError.
    obj.extract::<f64>().map_err(|_| bad())
}

/// An integer (Python or numpy; not a bool or a float) in `[lo, hi]`.
pub(crate) fn count(obj: &Bound<'_, PyAny>, field: &str, lo: u64, hi: u64, allowed: &str) -> Result<u64, Error> {
    let bad = || Error::config(field, show(obj), allowed);
    if is_text_or_bool(obj) || obj.is_instance_of::<PyFloat>() {
        return Err(bad());
    }
    let i = obj.call_method0("__index__").map_err(|_| bad())?;
    let v: i128 = i.extract().map_err(|_| bad())?;
    if v < lo as i128 || v > hi as i128 {
        return Err(bad());
    }
    Ok(v as u64)
}

/// A `(low, high)` pair of numbers (any sequence of two but text).
pub(crate) fn pair(obj: &Bound<'_, PyAny>, field: &str, unit: &str) -> Result<(f64, f64), Error> {
    let allowed = format!("must be a (low, high) pair of finite numbers with 0 <= low <= high ({unit})");
    let bad = || Error::config(field, show(obj), &allowed);
    if is_text_or_bool(obj) || obj.is_instance_of::<PyDict>() {
        return Err(bad());
    }
    let n = obj.len().map_err(|_| bad())?;
    if n != 2 {
        return Err(bad());
    }
    let lo = number(&obj.get_item(0).map_err(|_| bad())?, Domain::Config, field, &allowed)?;
    let hi = number(&obj.get_item(1).map_err(|_| bad())?, Domain::Config, field, &allowed)?;
    Ok((lo, hi))
}

/// One seed: an integer in [0, 2**64).
pub(crate) fn seed(obj: &Bound<'_, PyAny>, field: &str) -> Result<u64, Error> {
    count(obj, field, 0, u64::MAX, "must be an integer in [0, 2**64)")
}

/// Seeds as `reset` takes them: None (none), one integer (env `i` gets `seed + i`), or a
/// sequence of one integer per env (not for a `single` env's batch).
pub(crate) fn seeds(obj: Option<&Bound<'_, PyAny>>, num_envs: usize, single: bool) -> Result<Vec<u64>, Error> {
    let Some(obj) = obj.filter(|o| !o.is_none()) else {
        return Ok(vec![]);
    };
    if single
        || (!is_text_or_bool(obj) && obj.hasattr("__index__").unwrap_or(false) && !obj.is_instance_of::<PyFloat>())
    {
        // A single env takes one integer, nothing else.
        return Ok(vec![seed(obj, "seed")?]);
    }
    let allowed = format!("must be an integer in [0, 2**64), or a list of one such integer per env ({num_envs})");
    let bad = || Error::config("seed", show(obj), &allowed);
    if is_text_or_bool(obj) || obj.is_instance_of::<PyFloat>() || obj.is_instance_of::<PyDict>() {
        return Err(bad());
    }
    if obj.len().map_err(|_| bad())? != num_envs {
        return Err(bad());
    }
    (0..num_envs)
        .map(|i| seed(&obj.get_item(i).map_err(|_| bad())?, &format!("seed[{i}]")))
        .collect()
}

/// Reset options: a dict with `speed_kmh` and `gap_m` (None: drawn), and `reset_mask` (a
/// boolean per env) where `allow_mask`. Returns the options and the envs to reset.
pub(crate) fn reset_options(
    obj: Option<&Bound<'_, PyAny>>,
    num_envs: usize,
    allow_mask: bool,
) -> Result<(ResetOptions, Option<Vec<usize>>), Error> {
    let keys: &[&str] = if allow_mask {
        &["speed_kmh", "gap_m", "reset_mask"]
    } else {
        &["speed_kmh", "gap_m"]
    };
    let mut opt = ResetOptions::default();
    let Some(obj) = obj.filter(|o| !o.is_none()) else {
        return Ok((opt, None));
    };
    let Ok(d) = obj.cast::<PyDict>() else {
        return Err(Error::config(
            "options",
            show(obj),
            format!("must be a dict with keys {keys:?}"),
        ));
    };
    let mut unknown = vec![];
    let mut only = None;
    for (k, v) in d.iter() {
        let key = k.extract::<String>().unwrap_or_default();
        if !keys.contains(&key.as_str()) {
            unknown.push(show(&k));
            continue;
        }
        if v.is_none() {
            continue;
        }
        let field = format!("options[\"{key}\"]");
        match key.as_str() {
            "speed_kmh" => {
                opt.speed_kmh = Some(number(
                    &v,
                    Domain::Config,
                    &field,
                    "must be a finite number >= 0 (km/h)",
                )?)
            }
            "gap_m" => opt.gap_m = Some(number(&v, Domain::Config, &field, "must be a finite number >= 0 (m)")?),
            _ => only = Some(mask(&v, num_envs)?),
        }
    }
    if !unknown.is_empty() {
        unknown.sort();
        return Err(Error::rejected(
            Domain::Config,
            "options",
            unknown.join(", "),
            format!("{keys:?}"),
            format!("options: unknown keys [{}]; allowed: {keys:?}", unknown.join(", ")),
        ));
    }
    opt.validate()?;
    Ok((opt, only))
}

/// `reset_mask`: what numpy reads as an array of dtype bool and shape `(num_envs,)` (a bool
/// array, or a list of bools); integers, floats, objects or another shape are refused rather
/// than read for their truth. The indices that are set.
fn mask(v: &Bound<'_, PyAny>, num_envs: usize) -> Result<Vec<usize>, Error> {
    let allowed = format!("must be a boolean array of shape ({num_envs},)");
    let bad = || Error::config("options[\"reset_mask\"]", show(v), &allowed);
    let arr = match v.cast::<PyUntypedArray>() {
        Ok(a) => a.clone(),
        Err(_) => {
            if !(v.is_instance_of::<PyList>() || v.is_instance_of::<PyTuple>()) {
                return Err(bad());
            }
            v.py()
                .import("numpy")
                .and_then(|np| np.getattr("asarray"))
                .and_then(|f| f.call1((v,)))
                .ok()
                .and_then(|a| a.cast_into::<PyUntypedArray>().ok())
                .ok_or_else(bad)?
        }
    };
    if arr.dtype().kind() != b'b' || arr.shape() != [num_envs] {
        return Err(bad());
    }
    let arr = arr.cast::<PyArrayDyn<bool>>().map_err(|_| bad())?;
    let ro = arr.try_readonly().map_err(|_| bad())?;
    Ok(ro
        .as_array()
        .iter()
        .enumerate()
        .filter(|(_, &m)| m)
        .map(|(i, _)| i)
        .collect())
}

/// Whether numpy's dtype kind is a real number or bool (or objects, which are converted if they
/// are numbers, `None` becoming NaN).
fn real_kind(kind: u8) -> bool {
    matches!(kind, b'f' | b'i' | b'u' | b'b' | b'O')
}

/// Copy an action batch into the core (see [`Batch::set_actions`]), from a numpy array of any
/// real dtype, memory layout or alignment, or from anything numpy turns into one. `single`: the
/// shape is `(act_dim,)`, for a batch of one.
pub(crate) fn load_actions(b: &mut Batch, obj: &Bound<'_, PyAny>, single: bool) -> PyResult<()> {
    let py = obj.py();
    let ad = b.spec.act_dim;
    let want = if single {
        format!("({ad},)")
    } else {
        format!("({}, {ad})", b.num_envs)
    };
    let not_numeric = |why: String| -> PyErr {
        Error::rejected(
            Domain::Action,
            "action",
            show(obj),
            format!("a numeric array of shape {want}"),
            format!("action must be a numeric array of shape {want}: {why}"),
        )
        .into()
    };
    // Fast path: an aligned float32 array (what the faces and most agents pass).
    if let Ok(a) = obj.cast::<PyArrayDyn<f32>>() {
        let aligned = a.is_aligned();
        if aligned {
            let ro = a.try_readonly().map_err(|e| not_numeric(e.to_string()))?;
            b.check_action_shape(ro.shape(), single)?;
            // Memory order is the logical order only for a C-contiguous array (`as_slice` also
            // takes a Fortran-ordered one, whose memory order is the transpose's).
            match ro.as_slice() {
                Ok(contiguous) if a.is_c_contiguous() => b.set_actions_f32(contiguous)?,
                _ => b.set_actions(ro.as_array().iter().map(|&x| x as f64))?,
            }
            return Ok(());
        }
    }
    let arr = match obj.cast::<PyUntypedArray>() {
        Ok(a) => a.clone(),
        Err(_) => py
            .import("numpy")?
            .getattr("asarray")?
            .call1((obj,))
            .map_err(|e| not_numeric(e.value(py).to_string()))?
            .cast_into::<PyUntypedArray>()
            .map_err(|e| not_numeric(e.to_string()))?,
    };
    let kind = arr.dtype().kind();
    if !real_kind(kind) {
        return Err(not_numeric(format!("dtype {} is not a real number type", arr.dtype())));
    }
    b.check_action_shape(arr.shape(), single)?;
    let f: Bound<'_, PyArrayDyn<f64>> = arr
        .call_method1("astype", ("float64",))
        .and_then(|x| Ok(x.cast_into::<PyArrayDyn<f64>>()?))
        .map_err(|e| not_numeric(e.to_string()))?;
    let ro = f.readonly();
    b.set_actions(ro.as_array().iter().copied())?;
    Ok(())
}

/// Check that a Python object tree nests at most [`MAX_NESTING`] levels, holds at most
/// [`MAX_DOC_NODES`] values, has string keys and numbers, strings, lists and dicts for leaves,
/// without recursion (a self-containing list is deep, not endless).
pub(crate) fn check_tree(obj: &Bound<'_, PyAny>) -> Result<(), Error> {
    let mut stack: Vec<(Bound<'_, PyAny>, usize, String)> = vec![(obj.clone(), 0, String::new())];
    let mut nodes = 0usize;
    let at = |path: &str, what: String| {
        let message = if path.is_empty() {
            format!("scenario: {what}")
        } else {
            format!("scenario field {path}: {what}")
        };
        Error::rejected(
            Domain::Scenario,
            if path.is_empty() { "scenario" } else { path },
            "",
            what,
            message,
        )
    };
    while let Some((o, depth, path)) = stack.pop() {
        nodes += 1;
        if nodes > MAX_DOC_NODES {
            return Err(at(
                &path,
                format!("the document holds more than {MAX_DOC_NODES} values"),
            ));
        }
        if depth > MAX_NESTING {
            return Err(nesting_error(depth));
        }
        let child = |k: &str| {
            if path.is_empty() {
                k.to_string()
            } else {
                format!("{path}.{k}")
            }
        };
        if let Ok(d) = o.cast::<PyDict>() {
            for (k, v) in d.iter() {
                let Ok(key) = k.cast::<PyString>() else {
                    return Err(at(&path, format!("keys must be strings, got {}", show(&k))));
                };
                stack.push((v, depth + 1, child(&key.to_string())));
            }
        } else if o.is_instance_of::<PyList>() || o.is_instance_of::<PyTuple>() {
            for (i, v) in o.try_iter().map_err(|e| at(&path, e.to_string()))?.enumerate() {
                let v = v.map_err(|e| at(&path, e.to_string()))?;
                stack.push((v, depth + 1, format!("{path}[{i}]")));
            }
        } else {
            let leaf = o.is_none()
                || o.is_instance_of::<PyBool>()
                || o.is_instance_of::<PyInt>()
                || o.is_instance_of::<PyFloat>()
                || o.is_instance_of::<PyString>()
                || o.hasattr("__float__").unwrap_or(false);
            if !leaf {
                let tname = o.get_type().name().map(|n| n.to_string()).unwrap_or_default();
                return Err(at(
                    &path,
                    format!("unsupported type {tname}; expected a number, string, list or dict"),
                ));
            }
        }
    }
    Ok(())
}

/// A scenario dict as a validated scenario: checked for size and nesting first, `None` entries
/// dropped (they mean "the default"), then converted by `pythonize` into a value tree that keeps
/// NaN and inf (so validation, not the conversion, names them).
pub(crate) fn document(obj: &Bound<'_, PyAny>) -> Result<ValidScenario, Error> {
    if !obj.is_instance_of::<PyDict>() {
        return Err(Error::config("scenario", show(obj), "expected a dict"));
    }
    check_tree(obj)?;
    let clean = without_none(obj).map_err(|e| Error::Internal(e.to_string()))?;
    let tree: toml::Value = pythonize::depythonize(&clean).map_err(|e| {
        Error::rejected(
            Domain::Scenario,
            "scenario",
            show(obj),
            "numbers, strings, lists and dicts with string keys",
            format!("scenario: {e}"),
        )
    })?;
    ValidScenario::from_value(tree)
}

/// A copy of a (checked, so shallow) tree of dicts and lists with the `None` values of dicts left
/// out.
fn without_none<'py>(obj: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
    let py = obj.py();
    if let Ok(d) = obj.cast::<PyDict>() {
        let out = PyDict::new(py);
        for (k, v) in d.iter() {
            if !v.is_none() {
                out.set_item(k, without_none(&v)?)?;
            }
        }
        return Ok(out.into_any());
    }
    if obj.is_instance_of::<PyList>() || obj.is_instance_of::<PyTuple>() {
        let items: Vec<_> = obj.try_iter()?.map(|x| without_none(&x?)).collect::<PyResult<_>>()?;
        return Ok(PyList::new(py, items)?.into_any());
    }
    // numpy scalars as the Python numbers they stand for.
    let plain = obj.is_instance_of::<PyBool>()
        || obj.is_instance_of::<PyInt>()
        || obj.is_instance_of::<PyFloat>()
        || obj.is_instance_of::<PyString>();
    if !plain {
        if obj.hasattr("__index__")? {
            if let Ok(i) = obj.call_method0("__index__") {
                return Ok(i);
            }
        }
        if obj.hasattr("__float__")? {
            if let Ok(f) = obj.extract::<f64>() {
                return Ok(PyFloat::new(py, f).into_any());
            }
        }
    }
    Ok(obj.clone())
}
