//! Proves that `ActiveSetQp::solve` never allocates, with a counting global allocator.
//!
//! A separate test binary because a `#[global_allocator]` replaces the allocator of
//! the whole binary; `unsafe` is needed only to forward to the system allocator.

#[path = "../../tests/support/counting_alloc.rs"]
mod counting_alloc;
use counting_alloc::count_allocs;

use control::qp::{ActiveSetQp, QpProblem, QpStatus};

#[test]
fn solve_does_not_allocate() {
    // MPC-shaped rows (±L, ±I) and a handful of Hessians and right-hand sides, so
    // that cold and warm starts, additions, drops, Hessian refactoring, an
    // infeasible and an invalid problem are all exercised inside the counted region.
    let l = [1.0, 0.0, 0.0, 1.0, 1.0, 0.0, 1.0, 1.0, 1.0];
    let mut a = Vec::new();
    for sign in [1.0, -1.0] {
        a.extend(l.iter().map(|v| sign * v));
    }
    for sign in [1.0, -1.0] {
        for i in 0..3 {
            a.extend((0..3).map(|j| if i == j { sign } else { 0.0 }));
        }
    }
    let hs = [
        [4.0, 1.0, 0.5, 1.0, 3.0, 0.2, 0.5, 0.2, 2.0],
        [10.0, -2.0, 0.0, -2.0, 5.0, 1.0, 0.0, 1.0, 0.3],
    ];
    let not_spd = [1.0, 2.0, 0.0, 2.0, 1.0, 0.0, 0.0, 0.0, 1.0];
    let gs = [
        [-30.0, 5.0, 8.0],
        [1.0, 1.0, 1.0],
        [50.0, -40.0, 3.0],
        [0.0; 3],
    ];
    let bs = [
        [1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5],
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5],
        // u_max - u_prev = -1 with |Δu| <= 0.1: infeasible.
        [
            -1.0, -1.0, -1.0, 5.0, 5.0, 5.0, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1,
        ],
    ];
    let mut qp = ActiveSetQp::new(3, 12, 50);
    let mut x = [0.0; 3];
    // Capacity for all 72 pushes, so the bookkeeping itself does not allocate.
    let mut statuses = Vec::with_capacity(128);
    let allocs = count_allocs(|| {
        for h in hs.iter().chain([&not_spd]) {
            for g in &gs {
                for b in &bs {
                    let p = QpProblem {
                        n: 3,
                        m: 12,
                        h,
                        g,
                        a: &a,
                        b,
                    };
                    statuses.push(qp.solve(&p, &mut x));
                    statuses.push(qp.solve(&p, &mut x));
                }
            }
            qp.reset_warm_start();
        }
    });
    assert_eq!(allocs, 0, "solve allocated {allocs} times");
    for s in [
        QpStatus::Solved,
        QpStatus::Infeasible,
        QpStatus::InvalidProblem,
    ] {
        assert!(statuses.contains(&s), "{s:?} not exercised");
    }
}
