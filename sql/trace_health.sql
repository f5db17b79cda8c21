-- One row per trace: where it came from (traces) beside how far its recovery can be trusted
-- without ground truth (health, written by the traversals stage; see docs/recovery.md).
-- Registered by pipeline.formats.db.connect as the view `trace_health`; a trace whose
-- traversals were not recovered (rejected) has no health columns.

with final as (
    select
        t.trace,
        t.file,
        t.world,
        t.start_ns,
        t.start_utc,
        t.n_steps,
        h.method,
        h.n_events,
        h.overlap_s,
        h.n_overlapping,
        h.top_speed_m_s,
        h.n_too_fast,
        h.moving_s,
        h.explained_share,
        h.route_agreement,
        h.plausible,
        h.warning
    from traces as t
    left join health as h using (trace)
)

select * from final
order by trace
