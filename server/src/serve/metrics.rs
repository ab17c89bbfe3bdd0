//! `GET /metrics`: the server's state in the Prometheus text format (same access
//! rules as `/api`). Requests by route and status are counted as they come
//! ([`request_log`](super::request_log)); the rest is read at each scrape: every
//! running loop's wake-up lateness histogram, missed deadlines and ring overruns by
//! stage, the runs in the database by status, and the job pool's queue.

use std::borrow::Cow;
use std::fmt;

use axum::extract::State;
use axum::http::{HeaderValue, header};
use axum::response::{IntoResponse, Response};
use prometheus_client::encoding::{EncodeLabelSet, EncodeMetric, MetricEncoder, NoLabelSet};
use prometheus_client::metrics::counter::{ConstCounter, Counter};
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::ConstGauge;
use prometheus_client::metrics::{MetricType, TypedMetric};
use prometheus_client::registry::Registry;

use crate::serve::AppState;
use crate::serve::error::{ApiError, ApiResult};

/// The content type of the Prometheus text format.
const CONTENT_TYPE: &str = "text/plain; version=0.0.4; charset=utf-8";

/// Upper edges of the lateness histogram's buckets, ns (1 µs to 20 ms).
const LATENESS_EDGES_NS: [u64; 13] = [
    1_000, 5_000, 10_000, 20_000, 50_000, 100_000, 200_000, 500_000, 1_000_000, 2_000_000,
    5_000_000, 10_000_000, 20_000_000,
];

/// The labels of a counted request.
#[derive(Debug, Clone, Hash, PartialEq, Eq, EncodeLabelSet)]
struct RequestLabels {
    method: String,
    route: String,
    status: u16,
}

/// The counters kept between scrapes.
#[derive(Debug, Clone, Default)]
pub struct Metrics {
    requests: Family<RequestLabels, Counter>,
}

impl Metrics {
    /// Counts one answered request.
    pub fn request(&self, method: &str, route: &str, status: u16) {
        self.requests
            .get_or_create(&RequestLabels {
                method: method.to_owned(),
                route: route.to_owned(),
                status,
            })
            .inc();
    }
}

/// A loop's lateness histogram as read at the scrape, s.
#[derive(Debug)]
struct Lateness {
    sum_s: f64,
    count: u64,
    /// `(upper edge s, count in this bucket)`, the last edge `+Inf` (`f64::MAX`).
    buckets: Vec<(f64, u64)>,
}

impl Lateness {
    fn of(h: &realtime::DurationHistogram) -> Self {
        let cumulative = h.cumulative_at(&LATENESS_EDGES_NS);
        let count = h.count();
        let mut buckets = Vec::with_capacity(cumulative.len() + 1);
        let mut below = 0;
        for (edge, c) in LATENESS_EDGES_NS.iter().zip(&cumulative) {
            buckets.push((*edge as f64 / 1e9, c - below));
            below = *c;
        }
        // `f64::MAX` is how the encoder is told the `+Inf` bucket.
        buckets.push((f64::MAX, count.saturating_sub(below)));
        Self {
            sum_s: h.sum_ns() as f64 / 1e9,
            count,
            buckets,
        }
    }
}

impl TypedMetric for Lateness {
    const TYPE: MetricType = MetricType::Histogram;
}

impl EncodeMetric for Lateness {
    fn encode(&self, mut encoder: MetricEncoder) -> Result<(), fmt::Error> {
        encoder.encode_histogram::<NoLabelSet>(self.sum_s, self.count, &self.buckets, None)
    }
    fn metric_type(&self) -> MetricType {
        MetricType::Histogram
    }
}

fn label(name: &'static str, value: impl ToString) -> (Cow<'static, str>, Cow<'static, str>) {
    (Cow::Borrowed(name), Cow::Owned(value.to_string()))
}

/// Registers every running loop's figures, labelled by stage and run.
fn loops(registry: &mut Registry, s: &AppState) {
    for run_id in s.runs.running() {
        let Some(run) = s.runs.get(run_id) else {
            continue;
        };
        let c = run.telemetry.counters();
        let r = registry
            .sub_registry_with_label(label("stage_id", run.stage_id))
            .sub_registry_with_label(label("run_id", run_id));
        r.register(
            "loop_lateness_seconds",
            "How late each tick of the loop woke after its deadline",
            Lateness::of(&run.telemetry.lateness),
        );
        r.register(
            "loop_missed_deadlines",
            "Ticks whose work ended after the next tick's deadline",
            ConstCounter::new(c.missed_deadlines),
        );
        r.register(
            "loop_recorder_overruns",
            "Full-rate samples the recorder's ring had no room for",
            ConstCounter::new(c.samples_dropped),
        );
        r.register(
            "loop_live_overruns",
            "Live-plot buckets the live ring had no room for",
            ConstCounter::new(c.buckets_dropped),
        );
        r.register(
            "loop_ticks",
            "Ticks the loop has run",
            ConstCounter::new(c.ticks),
        );
    }
}

/// The runs in the database by status.
async fn runs_by_status(registry: &mut Registry, s: &AppState) -> ApiResult<()> {
    let rows: Vec<(String, i64)> =
        sqlx::query_as("SELECT status, COUNT(*) FROM runs GROUP BY status ORDER BY status")
            .fetch_all(&s.db)
            .await?;
    for (status, n) in rows {
        registry
            .sub_registry_with_label(label("status", status))
            .register("runs", "Runs in the lab database", ConstGauge::new(n));
    }
    Ok(())
}

/// `GET /metrics`.
pub async fn metrics(State(s): State<AppState>) -> ApiResult<Response> {
    let mut registry = Registry::with_prefix("piezolab");
    registry.register(
        "http_requests",
        "Requests answered, by method, matched route and status",
        s.metrics.requests.clone(),
    );
    registry.register(
        "jobs_queued",
        "Jobs waiting for a worker",
        ConstGauge::new(s.jobs.queued() as i64),
    );
    registry.register(
        "jobs_running",
        "Jobs running now",
        ConstGauge::new(s.jobs.running() as i64),
    );
    registry.register(
        "runs_active",
        "Loops running now",
        ConstGauge::new(s.runs.running().len() as i64),
    );
    runs_by_status(&mut registry, &s).await?;
    loops(&mut registry, &s);
    let mut text = String::new();
    prometheus_client::encoding::text::encode(&mut text, &registry)
        .map_err(|e| ApiError::internal("writing the metrics", &e))?;
    let mut response = text.into_response();
    response
        .headers_mut()
        .insert(header::CONTENT_TYPE, HeaderValue::from_static(CONTENT_TYPE));
    Ok(response)
}
