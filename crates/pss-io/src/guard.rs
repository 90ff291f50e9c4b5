//! Third-party decoders (LAS/LAZ, DICOM's pixel codecs) on hostile data:
//! a panic inside one becomes `None` (the reader turns it into a one-line
//! error naming the file), its message kept off stderr and counted for
//! the fuzz tests.

use std::cell::{Cell, RefCell};

thread_local! {
    static CAUGHT: Cell<u64> = const { Cell::new(0) };
    static DECODING: Cell<bool> = const { Cell::new(false) };
    static LAST_PANIC: RefCell<String> = const { RefCell::new(String::new()) };
}

/// How many decoder panics [`decoding`] has caught on this thread, and the
/// last one's message.
pub fn caught_panics() -> (u64, String) {
    (
        CAUGHT.with(|c| c.get()),
        LAST_PANIC.with(|p| p.borrow().clone()),
    )
}

/// A panic hook that keeps a decoder's panic off stderr (the command says
/// one line instead) and passes every other panic to the hook before it.
fn quiet_decoder_panics() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let before = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if DECODING.with(|d| d.get()) {
                LAST_PANIC.with(|p| p.replace(info.to_string()));
            } else {
                before(info)
            }
        }));
    });
}

/// Runs a decoder: `None` when it panicked.
pub(crate) fn decoding<T>(f: impl FnOnce() -> T) -> Option<T> {
    quiet_decoder_panics();
    let was = DECODING.with(|d| d.replace(true));
    let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(f));
    DECODING.with(|d| d.set(was));
    if r.is_err() {
        CAUGHT.with(|c| c.set(c.get() + 1));
    }
    r.ok()
}
