//! Reading one curve: its segments in order and its metadata, with what
//! every curve of the file shares.

use super::archive::Archive;
use super::grid::Grid;
use super::layout::CurveNode;
use super::properties::Props;
use super::segments::{read_segment, SegInfo};
use super::view::{Layers, View};
use crate::curve::{Curve, Metadata, SegmentKind};
use crate::formats::{FormatError, ReadOptions};

/// What every curve of a file shares.
pub(super) struct FileCtx<'a> {
    pub(super) opts: &'a ReadOptions,
    pub(super) top: &'a Props,
    pub(super) shared: Option<&'a Props>,
    pub(super) grid: Option<&'a Grid>,
    pub(super) indexed: bool,
}

impl FileCtx<'_> {
    /// Reads curve `index/<number>/` (or the single curve).
    pub(super) fn curve(
        &self,
        arc: &mut Archive<'_>,
        number: u64,
        node: &CurveNode,
    ) -> Result<Curve, FormatError> {
        let index_props = match (self.indexed, node.header) {
            (true, Some(i)) => Some(arc.props(i, &format!("index/{number}/header.properties"))?),
            (true, None) => Some(Props::default()),
            (false, _) => None,
        };
        let ctx = if self.indexed {
            format!("curve index/{number}")
        } else {
            "curve".to_string()
        };
        let layers = Layers {
            top: self.top,
            shared: self.shared,
            index: index_props.as_ref(),
        };
        read_curve(arc, &layers, node, self.opts, &ctx, self.grid)
    }
}

fn read_curve(
    arc: &mut Archive<'_>,
    layers: &Layers<'_>,
    node: &CurveNode,
    opts: &ReadOptions,
    ctx: &str,
    grid: Option<&Grid>,
) -> Result<Curve, FormatError> {
    let name = arc.name;
    let mut segments = Vec::new();
    let mut infos: Vec<SegInfo> = Vec::new();
    let mut meta = Metadata::default();
    let mut position_index = None;
    let mut t0 = 0.0;
    for s in 0u64.. {
        let Some(seg_node) = node.segments.get(&s) else {
            break;
        };
        let seg_ctx = format!("{ctx}, segment {s}");
        let header = seg_node.header.ok_or_else(|| {
            FormatError::malformed(name, format!("{seg_ctx}: no segment-header.properties"))
        })?;
        let seg_props = arc.props(header, &format!("{seg_ctx}: segment-header.properties"))?;
        let view = View::new(layers, &seg_props);
        if s == 0 {
            meta.position_x = view.typed_f64("header.position.x");
            meta.position_y = view.typed_f64("header.position.y");
            meta.instrument = view.typed("description.instrument").map(str::to_string);
            meta.software = view
                .typed("description.source-software")
                .map(str::to_string);
            position_index = view.typed_f64("header.position-index");
        }
        let (seg, info) = read_segment(arc, &view, seg_node, opts, t0, &seg_ctx)?;
        t0 += info.duration;
        segments.push(seg);
        infos.push(info);
    }
    if segments.is_empty() {
        return Err(FormatError::malformed(name, format!("{ctx}: no segment 0")));
    }
    let appr = infos.iter().find(|i| i.kind == SegmentKind::Approach);
    let retr = infos.iter().find(|i| i.kind == SegmentKind::Retract);
    let main = appr.or(infos.first());
    meta.spring_constant = main.and_then(|i| i.spring_constant);
    meta.sensitivity = main.and_then(|i| i.sensitivity);
    let speed = |i: &SegInfo| {
        let d = i.planned_duration.unwrap_or(i.duration);
        let v = (i.z_start? - i.z_end?).abs() / d;
        (v.is_finite() && d > 0.0).then_some(v)
    };
    meta.speed_approach = appr.and_then(speed);
    meta.speed_retract = retr.and_then(speed);
    meta.sampling_rate = appr.and_then(|i| {
        let r = i.points as f64 / i.duration;
        (r.is_finite() && i.duration > 0.0).then_some(r)
    });
    meta.setpoint =
        appr.and_then(|i| Some(i.setpoint_volts? * meta.spring_constant? * meta.sensitivity?));
    meta.date = main.and_then(|i| i.time_stamp.clone());
    meta.grid_index = grid.and_then(|g| g.index(position_index, meta.position_x, meta.position_y));
    Ok(Curve {
        source: String::new(),
        index: 0,
        segments,
        meta,
    })
}
