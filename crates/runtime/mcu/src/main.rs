//! dt-runtime on a Cortex-M4F: reads `model.tdt` through semihosting, runs the forward pass on a
//! full context (the steady state of an episode), and prints one JSON line with the action, the
//! context and the instructions one action took, counted by QEMU's `-icount shift=0` (one
//! instruction per nanosecond of virtual time) on the CMSDK timer clocked at 25 MHz: 40
//! instructions per tick.
#![no_std]
#![no_main]

use core::fmt::Write;

use cortex_m_rt::entry;
use cortex_m_semihosting::{debug, hio, syscall};
use dt_runtime::{Context, Model, Policy};

/// Instructions per tick of the 25 MHz timer under `-icount shift=0`.
const INSTRUCTIONS_PER_TICK: u64 = 40;
/// CMSDK APB timer 0 of the MPS2 boards.
const TIMER0: usize = 0x4000_0000;

const MAX_BLOB: usize = 3 << 20;
const MAX_SCRATCH: usize = 64 * 1024;
const MAX_K: usize = 64;
const MAX_STATE: usize = 32;
const MAX_ACT: usize = 16;

static mut BLOB: [u8; MAX_BLOB] = [0; MAX_BLOB];
static mut SCRATCH: [f32; MAX_SCRATCH] = [0.0; MAX_SCRATCH];

#[panic_handler]
fn panic(info: &core::panic::PanicInfo<'_>) -> ! {
    if let Ok(mut out) = hio::hstderr() {
        let _ = writeln!(out, "panic: {info}");
    }
    stop(debug::EXIT_FAILURE)
}

/// Ends the emulation with `code`; on real hardware (no debugger to stop it) waits for interrupts.
fn stop(code: debug::ExitStatus) -> ! {
    debug::exit(code);
    loop {
        cortex_m::asm::wfi();
    }
}

/// Stops with `message` on the host's stderr and a failing exit code.
fn fail(message: &str) -> ! {
    if let Ok(mut out) = hio::hstderr() {
        let _ = writeln!(out, "error: {message}");
    }
    stop(debug::EXIT_FAILURE)
}

/// Reads the host file `name` (NUL-terminated) into `buf`: its length, or `None` if the host
/// has no such file.
fn read_host_file(name: &[u8], buf: &mut [u8]) -> Option<usize> {
    // SAFETY: semihosting calls with valid pointers and lengths; QEMU serves them.
    unsafe {
        let fd = syscall!(OPEN, name.as_ptr(), 1usize, name.len() - 1) as isize;
        if fd < 0 {
            return None;
        }
        let len = syscall!(FLEN, fd) as usize;
        if len > buf.len() {
            fail("a host file is larger than this program's buffer for it");
        }
        let left = syscall!(READ, fd, buf.as_mut_ptr(), len);
        syscall!(CLOSE, fd);
        if left != 0 {
            fail("short read of a host file");
        }
        Some(len)
    }
}

/// The little-endian 32-bit word `i` of `bytes`.
fn word(bytes: &[u8], i: usize) -> u32 {
    let b = &bytes[4 * i..4 * i + 4];
    u32::from_le_bytes([b[0], b[1], b[2], b[3]])
}

fn timer_start() {
    // SAFETY: the MPS2 timer's registers; nothing else uses them.
    unsafe {
        core::ptr::write_volatile((TIMER0 + 0x08) as *mut u32, u32::MAX);
        core::ptr::write_volatile((TIMER0 + 0x04) as *mut u32, u32::MAX);
        core::ptr::write_volatile(TIMER0 as *mut u32, 1);
    }
}

fn timer_value() -> u32 {
    // SAFETY: reading the running timer's counter.
    unsafe { core::ptr::read_volatile((TIMER0 + 0x04) as *const u32) }
}

fn print_floats(out: &mut impl Write, v: &[f32]) {
    let _ = out.write_str("[");
    for (i, x) in v.iter().enumerate() {
        let _ = write!(out, "{}{x:?}", if i == 0 { "" } else { "," });
    }
    let _ = out.write_str("]");
}

/// Timer ticks of one step of a policy that carries block 0's projections, in its steady
/// state: K steps first, so the window is full and slides, then the one timed. Its
/// observations are the context's states, in turn.
fn policy_step_ticks(model: Model<'_>, memory: &mut [f32], states: &[f32]) -> u32 {
    let c = *model.config();
    let needed = Policy::carrying_memory_len(&model);
    if needed > memory.len() {
        fail("the model's carrying policy is larger than this program's memory");
    }
    let mut timesteps = [0u32; MAX_K];
    let memory = &mut memory[..needed];
    let mut policy = Policy::new(model, memory, &mut timesteps[..c.context], 200.0)
        .unwrap_or_else(|_| fail("cannot make a policy"));
    if !policy.carries() {
        fail("the policy does not carry in its carrying memory");
    }
    let mut action = [0.0f32; MAX_ACT];
    let rows = states.len() / c.state_dim;
    let mut step = |i: usize| {
        let obs = &states[(i % rows) * c.state_dim..][..c.state_dim];
        policy
            .act(obs, 1.0, &mut action[..c.act_dim])
            .unwrap_or_else(|_| fail("a policy step failed"));
    };
    for i in 0..c.context {
        step(i);
    }
    let t0 = timer_value();
    step(c.context);
    t0 - timer_value()
}

/// The context the board runs: read from `context.bin` or made up as `bench runtime`'s.
struct ContextBuf {
    states: [f32; MAX_K * MAX_STATE],
    actions: [f32; MAX_K * MAX_ACT],
    returns: [f32; MAX_K],
    timesteps: [u32; MAX_K],
}

impl ContextBuf {
    /// Fills the buffers for a model of config `c`; returns the timesteps and action rows.
    /// `context.bin` (from run-qemu.sh): u32 n, u32 action rows, then the states, actions and
    /// returns-to-go as f32 and the timesteps as u32, little-endian. Without it, the full
    /// context `tinydt bench runtime` times (`OwnedContext::full`, written out here: this
    /// program has no allocator).
    fn load(&mut self, c: &dt_runtime::Config) -> (usize, usize) {
        let (k, sd, ad) = (c.context, c.state_dim, c.act_dim);
        let mut file = [0u8; 4 * (2 + MAX_K * (MAX_STATE + MAX_ACT + 2))];
        let Some(len) = read_host_file(b"context.bin\0", &mut file) else {
            let first = c.max_ep_len.saturating_sub(k).min(500) as u32;
            for (i, s) in self.states[..k * sd].iter_mut().enumerate() {
                *s = ((i * 7919) % 200) as f32 / 100.0 - 1.0;
            }
            for (i, a) in self.actions[..(k - 1) * ad].iter_mut().enumerate() {
                *a = ((i * 104_729) % 200) as f32 / 200.0 - 0.5;
            }
            for i in 0..k {
                self.returns[i] = 200.0 - i as f32;
                self.timesteps[i] = (first + i as u32).min(c.max_ep_len as u32 - 1);
            }
            return (k, k - 1);
        };
        let (n, na) = (word(&file, 0) as usize, word(&file, 1) as usize);
        let words = 2 + n * sd + na * ad + 2 * n;
        if n == 0 || n > k || (na != n && na + 1 != n) || len != 4 * words {
            fail("context.bin does not fit this model");
        }
        let f = |i: usize| f32::from_bits(word(&file, i));
        let mut at = 2;
        for v in self.states[..n * sd]
            .iter_mut()
            .chain(&mut self.actions[..na * ad])
        {
            *v = f(at);
            at += 1;
        }
        for r in self.returns[..n].iter_mut() {
            *r = f(at);
            at += 1;
        }
        for t in self.timesteps[..n].iter_mut() {
            *t = word(&file, at);
            at += 1;
        }
        (n, na)
    }

    /// The context as JSON (`states`, `actions`, `returns_to_go`, `timesteps`), `n` timesteps
    /// and `n_act` action rows of a model with `sd` observations and `ad` actions.
    fn print(&self, out: &mut impl Write, n: usize, n_act: usize, sd: usize, ad: usize) {
        let _ = out.write_str("{\"states\":[");
        for i in 0..n {
            let _ = out.write_str(if i == 0 { "" } else { "," });
            print_floats(out, &self.states[i * sd..(i + 1) * sd]);
        }
        let _ = out.write_str("],\"actions\":[");
        for i in 0..n_act {
            let _ = out.write_str(if i == 0 { "" } else { "," });
            print_floats(out, &self.actions[i * ad..(i + 1) * ad]);
        }
        let _ = out.write_str("],\"returns_to_go\":");
        print_floats(out, &self.returns[..n]);
        let _ = out.write_str(",\"timesteps\":[");
        for (i, t) in self.timesteps[..n].iter().enumerate() {
            let _ = write!(out, "{}{t}", if i == 0 { "" } else { "," });
        }
        let _ = out.write_str("]}");
    }
}

#[entry]
fn main() -> ! {
    // SAFETY: single-threaded program; the statics are used here only.
    let (blob, scratch) = unsafe {
        let blob = &mut *core::ptr::addr_of_mut!(BLOB);
        let scratch = &mut *core::ptr::addr_of_mut!(SCRATCH);
        (blob, scratch)
    };
    let len = read_host_file(b"model.tdt\0", blob)
        .unwrap_or_else(|| fail("cannot open model.tdt on the host (run from its folder)"));
    let model =
        Model::parse(&blob[..len]).unwrap_or_else(|_| fail("model.tdt is not a valid blob"));
    let c = *model.config();
    let (k, sd, ad) = (c.context, c.state_dim, c.act_dim);
    if k > MAX_K || sd > MAX_STATE || ad > MAX_ACT || model.scratch_len() > MAX_SCRATCH {
        fail("the model is larger than this program's buffers");
    }
    let mut buf = ContextBuf {
        states: [0.0; MAX_K * MAX_STATE],
        actions: [0.0; MAX_K * MAX_ACT],
        returns: [0.0; MAX_K],
        timesteps: [0; MAX_K],
    };
    let (n, n_act) = buf.load(&c);
    let ContextBuf {
        states,
        actions,
        returns,
        timesteps,
    } = &buf;
    let ctx = Context {
        states: &states[..n * sd],
        actions: &actions[..n_act * ad],
        returns_to_go: &returns[..n],
        timesteps: &timesteps[..n],
    };
    let mut action = [0.0f32; MAX_ACT];
    timer_start();
    let t0 = timer_value();
    model
        .infer(&ctx, &mut scratch[..model.scratch_len()], &mut action[..ad])
        .unwrap_or_else(|_| fail("inference failed"));
    let ticks = t0 - timer_value();
    let policy_ticks = policy_step_ticks(model, &mut scratch[..], &states[..n * sd]);

    let mut out = hio::hstdout().unwrap_or_else(|_| fail("no semihosting stdout"));
    let _ = write!(
        out,
        "{{\"target\":\"thumbv7em-none-eabihf\",\"machine\":\"mps2-an386\",\"timer_ticks_per_action\":{ticks},\"instructions_per_action\":{},\"scratch_bytes\":{},\"policy_instructions_per_action\":{},\"policy_memory_bytes\":{},\"action\":",
        ticks as u64 * INSTRUCTIONS_PER_TICK,
        4 * model.scratch_len(),
        policy_ticks as u64 * INSTRUCTIONS_PER_TICK,
        4 * Policy::carrying_memory_len(&model)
    );
    print_floats(&mut out, &action[..ad]);
    let _ = out.write_str(",\"context\":");
    buf.print(&mut out, n, n_act, sd, ad);
    let _ = out.write_str("}\n");
    stop(debug::EXIT_SUCCESS)
}
