-- The dataset page: every file set aside or salvaged in part, the stage that did it and why,
-- with the world of the trace where the trace was ingested (null when it never was).

with rejected as (
    select
        trace,
        file,
        stage,
        reason,
        partial
    from rejects
),

worlds as (
    select
        trace,
        world
    from traces
),

final as (
    select
        rejected.file,
        rejected.trace,
        worlds.world,
        rejected.stage,
        rejected.partial,
        rejected.reason
    from rejected
    left join worlds on rejected.trace = worlds.trace
)

select * from final
order by file, stage, trace
