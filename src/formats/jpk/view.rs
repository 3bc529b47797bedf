//! The merged property view of one (curve, segment): top-level header,
//! shared-data substitution, segment header and index header, in that order.

use super::properties::{is_nan_value, parse_f64, Props};

/// Prefixes of the series/map keys (`<type>.header.position.x`, …).
pub(super) const TYPES: [&str; 4] = [
    "force-scan-map",
    "force-scan-series",
    "quantitative-imaging-map",
    "quantitative-imaging-series",
];

/// Property files shared by every segment of a curve.
pub(super) struct Layers<'a> {
    pub(super) top: &'a Props,
    pub(super) shared: Option<&'a Props>,
    /// `index/N/header.properties` (indexed hierarchy only; for the single
    /// hierarchy the top-level header plays this role).
    pub(super) index: Option<&'a Props>,
}

/// The merged view of one (curve, segment), without copying: lookups go
/// top-level header → shared-data substitution → segment header → index
/// header, and NaN values count as absent.
pub(super) struct View<'a> {
    top: &'a Props,
    shared: Option<&'a Props>,
    seg: &'a Props,
    index: Option<&'a Props>,
    /// `(head, mediator, value)` of every `head.mediator.*=value` key,
    /// longest head first.
    mediators: Vec<(&'a str, &'a str, &'a str)>,
}

impl<'a> View<'a> {
    pub(super) fn new(layers: &Layers<'a>, seg: &'a Props) -> View<'a> {
        let mut mediators: Vec<(&'a str, &'a str, &'a str)> = Vec::new();
        if layers.shared.is_some() {
            for props in layers.index.into_iter().chain(std::iter::once(seg)) {
                for (key, value) in props.iter() {
                    let Some(stem) = key.strip_suffix(".*") else {
                        continue;
                    };
                    let Some((head, mediator)) = stem.rsplit_once('.') else {
                        continue;
                    };
                    let value = value.trim();
                    match mediators
                        .iter_mut()
                        .find(|m| m.0 == head && m.1 == mediator)
                    {
                        Some(m) => m.2 = value,
                        None => mediators.push((head, mediator, value)),
                    }
                }
            }
            mediators.sort_by_key(|m| std::cmp::Reverse(m.0.len()));
        }
        View {
            top: layers.top,
            shared: layers.shared,
            seg,
            index: layers.index,
            mediators,
        }
    }

    fn raw(&self, key: &str) -> Option<&'a str> {
        if let Some(v) = self.top.get(key) {
            return Some(v);
        }
        if let Some(shared) = self.shared {
            for &(head, mediator, value) in &self.mediators {
                let Some(rest) = key.strip_prefix(head).and_then(|r| r.strip_prefix('.')) else {
                    continue;
                };
                if let Some(v) = shared.get_parts(&[mediator, ".", value, ".", rest]) {
                    return Some(v);
                }
            }
        }
        self.seg
            .get(key)
            .or_else(|| self.index.and_then(|p| p.get(key)))
    }

    /// The merged value of `key` (NaN values count as absent).
    pub(super) fn get(&self, key: &str) -> Option<&'a str> {
        self.raw(key).filter(|v| !is_nan_value(v))
    }

    /// The merged value of `key` as a number.
    pub(super) fn get_f64(&self, key: &str) -> Option<f64> {
        self.raw(key).and_then(parse_f64)
    }

    /// First non-empty `<type>.<suffix>` over the known series/map types.
    pub(super) fn typed(&self, suffix: &str) -> Option<&'a str> {
        TYPES
            .iter()
            .filter_map(|t| self.get(&format!("{t}.{suffix}")))
            .map(str::trim)
            .find(|v| !v.is_empty())
    }

    pub(super) fn typed_f64(&self, suffix: &str) -> Option<f64> {
        TYPES
            .iter()
            .find_map(|t| self.get_f64(&format!("{t}.{suffix}")))
    }
}
