use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
struct Tracing;
thread_local! { static ARMED: Cell<bool> = const { Cell::new(false) }; static IN: Cell<bool> = const { Cell::new(false) }; }
unsafe impl GlobalAlloc for Tracing {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        if ARMED.with(|a| a.get()) && !IN.with(|i| i.get()) {
            IN.with(|i| i.set(true));
            eprintln!("ALLOC size {} align {}\n{}", l.size(), l.align(), std::backtrace::Backtrace::force_capture());
            IN.with(|i| i.set(false));
        }
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) { unsafe { System.dealloc(p, l) } }
}
#[global_allocator] static G: Tracing = Tracing;
#[test]
fn trace() {
    let domain = wtm_ipc::DomainGuard::unique().expect("domain");
    let args = wtm_runtime::CommonArgs::parse(["--domain", domain.name()]).expect("args");
    let mut h = wtm_runtime::Harness::new(&args, "alloc-probe", 100).expect("harness");
    h.startup_complete();
    h.publish_heartbeat().expect("warm-up");
    h.publish_heartbeat().expect("warm-up");
    ARMED.with(|a| a.set(true));
    h.publish_heartbeat().expect("hb");
    ARMED.with(|a| a.set(false));
}
