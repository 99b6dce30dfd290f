//! Everything selfsense sends to the Rerun viewer: where (web viewer,
//! native viewer, a running viewer, an `.rrd` file), the blueprint, and the
//! entity paths of a sample.
//!
//! Entity paths:
//!
//! * `camera/image` — the frame (JPEG); `camera/saliency` — the saliency
//!   heat map over it (RGBA, alpha growing with saliency);
//! * `lanes/p_self` — the network's probability of self; `lanes/predicted`,
//!   `lanes/truth`, `lanes/label` — 1 self, 0 environment;
//!   `lanes/agreement` — 1 when the prediction matches the truth (or label);
//! * `state` — a text log line whenever the predicted state changes;
//! * `joints/{position,velocity,effort}/NAME` — the 17 joints;
//! * `metrics/{accuracy,latency_ms,skipped}`, `confusion` (Markdown table);
//! * `disagreements` (review: the samples where prediction, label and truth
//!   differ, with their times).

use std::net::IpAddr;

use rerun::blueprint::{
    Blueprint, Horizontal, Spatial2DView, TextDocumentView, TextLogView, TimeSeriesView, Vertical,
};

/// Where the stream goes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Target {
    /// Serve the bundled web viewer and a gRPC proxy.
    Web {
        /// Address both servers bind (127.0.0.1 unless asked otherwise; any
        /// other is warned about on stderr, as the servers have no
        /// authentication).
        bind: IpAddr,
        /// Web viewer port.
        web_port: u16,
        /// gRPC proxy port.
        grpc_port: u16,
        /// Server memory limit, e.g. `25%` or `2GB`.
        memory_limit: String,
    },
    /// Start the native viewer (`rerun` on PATH) and stream to it.
    Spawn,
    /// Stream to a running viewer, `rerun+http://HOST:PORT/proxy`.
    Connect(String),
    /// Only write `--save`.
    None,
}

/// A connected stream and what keeps its servers alive.
pub struct Viewer {
    /// The stream to log to.
    pub rec: rerun::RecordingStream,
    /// The URL to open, when serving the web viewer.
    pub url: Option<String>,
}

/// The layout: frame and saliency beside the prediction lanes and the
/// confusion matrix; the joint plots below; state changes and disagreements.
#[must_use]
pub fn blueprint() -> Blueprint {
    Blueprint::new(
        Vertical::new([
            Horizontal::new([
                Spatial2DView::new("Camera + saliency")
                    .with_origin("camera")
                    .into(),
                Vertical::new([
                    TimeSeriesView::new("Prediction vs truth")
                        .with_origin("lanes")
                        .into(),
                    Horizontal::new([
                        TextDocumentView::new("Confusion")
                            .with_origin("confusion")
                            .into(),
                        TextLogView::new("State").with_origin("state").into(),
                    ])
                    .into(),
                ])
                .with_row_shares([3.0, 2.0])
                .into(),
            ])
            .with_column_shares([3.0, 2.0])
            .into(),
            Horizontal::new([
                TimeSeriesView::new("Joint position (rad)")
                    .with_origin("joints/position")
                    .into(),
                TimeSeriesView::new("Joint velocity (rad/s)")
                    .with_origin("joints/velocity")
                    .into(),
                TimeSeriesView::new("Joint effort (N·m)")
                    .with_origin("joints/effort")
                    .into(),
                TimeSeriesView::new("Latency, accuracy, skipped")
                    .with_origin("metrics")
                    .into(),
            ])
            .into(),
        ])
        .with_row_shares([3.0, 2.0]),
    )
}

/// Opens the stream to `target`, also saving to `save` when given.
pub fn open(
    app: &'static str,
    target: &Target,
    save: Option<&std::path::Path>,
) -> anyhow::Result<Viewer> {
    open_with(app, target, save, blueprint())
}

/// Opens the stream to `target` with `blueprint`, also saving to `save`.
pub fn open_with(
    app: &'static str,
    target: &Target,
    save: Option<&std::path::Path>,
    blueprint: Blueprint,
) -> anyhow::Result<Viewer> {
    let builder = rerun::RecordingStreamBuilder::new(app).with_blueprint(blueprint);
    let mut url = None;
    let rec = match target {
        Target::Web {
            bind,
            web_port,
            grpc_port,
            memory_limit,
        } => {
            warn_if_exposed(*bind, *web_port, *grpc_port);
            let options = rerun::ServerOptions {
                memory_limit: rerun::MemoryLimit::parse(memory_limit)
                    .map_err(|e| anyhow::anyhow!("--server-memory-limit {memory_limit}: {e}"))?,
                ..Default::default()
            };
            // The gRPC server parses "{ip}:{port}", so an IPv6 address goes
            // in brackets; the web viewer parses the address alone.
            let grpc_ip = match bind {
                IpAddr::V4(v4) => v4.to_string(),
                IpAddr::V6(v6) => format!("[{v6}]"),
            };
            let rec = match save {
                Some(path) => builder.set_sinks((
                    rerun::grpc_server::GrpcServerSink::new(&grpc_ip, *grpc_port, options)?,
                    rerun::sink::FileSink::new(path)?,
                ))?,
                None => builder.serve_grpc_opts(grpc_ip, *grpc_port, options)?,
            };
            let host = url_host(*bind);
            let proxy = format!("rerun+http://{host}:{grpc_port}/proxy");
            let server = rerun::serve_web_viewer(rerun::web_viewer::WebViewerConfig {
                bind_ip: bind.to_string(),
                web_port: (*web_port).into(),
                connect_to: vec![proxy.clone()],
                open_browser: false,
                ..Default::default()
            })?;
            url = Some(format!(
                "http://{host}:{web_port}/?url={}",
                proxy.replace('+', "%2B")
            ));
            // It serves until the process exits (its handle is not nameable
            // outside rerun, so it cannot be kept in `Viewer`).
            server.detach();
            rec
        }
        Target::Spawn | Target::Connect(_) if save.is_some() => {
            anyhow::bail!(
                "--save goes with --viewer web or --viewer none, not with spawn or connect"
            )
        }
        Target::Spawn => builder.spawn()?,
        Target::Connect(url) => builder.connect_grpc_opts(url.clone())?,
        Target::None => match save {
            Some(path) => builder.save(path)?,
            // Only the command's own outputs (predictions file, report).
            None => rerun::RecordingStream::disabled(),
        },
    };
    Ok(Viewer { rec, url })
}

/// Says on stderr when the servers can be reached from other machines:
/// neither the web viewer nor the gRPC proxy asks who is connecting.
fn warn_if_exposed(bind: IpAddr, web_port: u16, grpc_port: u16) {
    if bind.is_loopback() {
        return;
    }
    let reach = if bind.is_unspecified() {
        format!("every network interface of this machine ({bind})")
    } else {
        format!("{bind}, reachable from its network")
    };
    eprintln!(
        "warning: --bind {bind} serves the web viewer (port {web_port}) and its gRPC proxy (port {grpc_port}) on {reach}, \
         with no authentication: anyone who can reach them can watch the camera stream and send data into it. \
         Leave --bind out to serve on 127.0.0.1 only."
    );
}

/// The host part of the printed URLs: the address bound, or for "every
/// interface" (0.0.0.0, ::) this machine's name, which other machines can
/// use (127.0.0.1 when it has none).
fn url_host(bind: IpAddr) -> String {
    match bind {
        ip if ip.is_unspecified() => hostname().unwrap_or_else(|| "127.0.0.1".to_owned()),
        IpAddr::V4(v4) => v4.to_string(),
        IpAddr::V6(v6) => format!("[{v6}]"),
    }
}

/// The kernel's name for this machine, if it has a usable one.
fn hostname() -> Option<String> {
    let name = std::fs::read_to_string("/proc/sys/kernel/hostname").ok()?;
    let name = name.trim();
    let usable = !name.is_empty()
        && name != "(none)"
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '.');
    usable.then(|| name.to_owned())
}

/// The recorder's live preview at `target` (and `save`): the camera and the
/// joint positions.
pub fn open_preview(target: &Target, save: Option<&std::path::Path>) -> anyhow::Result<Viewer> {
    let blueprint = Blueprint::new(
        Horizontal::new([
            Spatial2DView::new("Camera").with_origin("camera").into(),
            TimeSeriesView::new("Joint position (rad)")
                .with_origin("joints/position")
                .into(),
        ])
        .with_column_shares([3.0, 2.0]),
    );
    open_with("selfsense_record", target, save, blueprint)
}

/// Logs what the recorder hands over until it stops sending.
pub fn run_preview(
    viewer: &Viewer,
    rx: &crossbeam_channel::Receiver<selfsense_recorder::record::PreviewItem>,
) -> anyhow::Result<()> {
    use selfsense_recorder::record::PreviewItem;
    let rec = &viewer.rec;
    for item in rx {
        match item {
            PreviewItem::Image(log, image) => {
                rec.set_timestamp_nanos_since_epoch("receive", log as i64);
                let rgb = image::RgbImage::from_raw(image.width, image.height, image.to_rgb8()?)
                    .ok_or_else(|| anyhow::anyhow!("frame size mismatch"))?;
                // At most 640 wide: a preview, not the recording.
                let rgb = if rgb.width() > 640 {
                    let h = rgb.height() * 640 / rgb.width();
                    image::imageops::resize(&rgb, 640, h, image::imageops::FilterType::Triangle)
                } else {
                    rgb
                };
                let mut jpeg = Vec::new();
                image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, 75)
                    .encode_image(&rgb)?;
                rec.log(
                    "camera/image",
                    &rerun::EncodedImage::new(jpeg).with_media_type(rerun::MediaType::JPEG),
                )?;
            }
            PreviewItem::Joints(log, joints) => {
                rec.set_timestamp_nanos_since_epoch("receive", log as i64);
                for (name, position) in joints.name.iter().zip(&joints.position) {
                    rec.log(
                        format!("joints/position/{name}"),
                        &rerun::Scalars::single(*position),
                    )?;
                }
            }
        }
    }
    rec.flush_blocking()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn urls_name_the_address_bound_or_this_machine() {
        assert_eq!(url_host(IpAddr::from([127, 0, 0, 1])), "127.0.0.1");
        assert_eq!(url_host(IpAddr::from([192, 168, 1, 5])), "192.168.1.5");
        assert_eq!(url_host("::1".parse().unwrap()), "[::1]");
        let any = url_host(IpAddr::from([0, 0, 0, 0]));
        assert_ne!(any, "0.0.0.0");
        assert_eq!(url_host("::".parse().unwrap()), any);
    }
}
