-- The recovery page: each trace's recovery health without ground truth (the trace_health view:
-- traces joined to the health table the traversals stage writes), the implausible first.

with recovered as (
    select
        trace,
        method,
        n_events,
        overlap_s,
        n_overlapping,
        n_too_fast,
        top_speed_m_s,
        moving_s,
        explained_share,
        route_agreement,
        plausible,
        warning
    from trace_health
    where method is not null
),

final as (
    select * from recovered
)

select * from final
order by plausible, trace
