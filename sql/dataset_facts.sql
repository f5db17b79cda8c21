-- Facts about a dataset for the learning report: how many traces and traversals it holds, when
-- it starts and the robots' mean commanded speed.

with robot_traces as (
    select trace, start_ns
    from traces
    where kind = 'robot'
),

traversals as (
    select
        events.trace,
        events.support,
        events.speed_cm_s
    from events
    inner join robot_traces on events.trace = robot_traces.trace
    where events.kind = 'traversal'
),

final as (
    select
        (select count(*) from robot_traces) as traces,
        count(*) as traversals,
        coalesce(sum(support), 0) as support,
        (select min(start_ns) from robot_traces) as first_ns,
        avg(speed_cm_s) as mean_speed_cm_s
    from traversals
)

select * from final
