//! Third-party decoders (LAS/LAZ, DICOM's pixel codecs) on hostile data:
//! a panic inside one becomes `None` (the reader turns it into a one-line
//! error naming the file), its message kept off stderr and counted for
//! the fuzz tests, which run every reader under the same hook
//! ([`quietly`]).

use std::cell::{Cell, RefCell};

thread_local! {
    static CAUGHT: Cell<u64> = const { Cell::new(0) };
    static DECODING: Cell<bool> = const { Cell::new(false) };
    static LAST_PANIC: RefCell<String> = const { RefCell::new(String::new()) };
}

/// How many decoder panics the readers have caught on this thread, and the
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

/// Runs a decoder: `None` when it panicked (counted in [`caught_panics`]).
pub(crate) fn decoding<T>(f: impl FnOnce() -> T) -> Option<T> {
    let r = quietly(f);
    if r.is_err() {
        CAUGHT.with(|c| c.set(c.get() + 1));
    }
    r.ok()
}

/// Runs `f` with a panic inside it kept off stderr: `Err` with the panic's
/// message when it panicked (the fuzz tests judge every reader so).
pub fn quietly<T>(f: impl FnOnce() -> T) -> Result<T, String> {
    quiet_decoder_panics();
    let was = DECODING.with(|d| d.replace(true));
    let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(f));
    DECODING.with(|d| d.set(was));
    r.map_err(|_| LAST_PANIC.with(|p| p.borrow().clone()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn panics_become_errors_with_their_message() {
        assert_eq!(quietly(|| 7), Ok(7));
        let e = quietly(|| -> u8 { panic!("a hostile frame") }).unwrap_err();
        assert!(e.contains("a hostile frame"), "{e}");
        let before = caught_panics().0;
        assert!(decoding(|| -> u8 { panic!("inner") }).is_none());
        // nested: the decoder's panic is caught and counted, the outer run is fine
        assert_eq!(
            quietly(|| decoding(|| -> u8 { panic!("nested") })),
            Ok(None)
        );
        assert_eq!(caught_panics().0, before + 2);
        assert!(caught_panics().1.contains("nested"));
    }
}
