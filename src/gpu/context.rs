//! The wgpu device of the solver: adapter and device requests, the limits the solver needs, error
//! capture (validation errors, out-of-memory and device loss are recorded, never panicked on) and
//! asynchronous readback that works on the web (map_async + await; natively the device is polled).

use std::future::Future;
use std::pin::Pin;
use std::sync::{Arc, Mutex};
use std::task::{Context, Poll, Waker};

use super::GpuError;

/// Which adapters may be used.
#[derive(Clone, Debug)]
pub struct GpuOptions {
    /// Backends to try (natively: Vulkan, Metal, DX12, GL; on the web: WebGPU). Empty = no adapter,
    /// which tests use to prove the CPU fallback.
    pub backends: wgpu::Backends,
}

impl Default for GpuOptions {
    fn default() -> Self {
        let backends = if cfg!(target_arch = "wasm32") {
            wgpu::Backends::BROWSER_WEBGPU
        } else {
            wgpu::Backends::from_env().unwrap_or(wgpu::Backends::all() - wgpu::Backends::BROWSER_WEBGPU)
        };
        Self { backends }
    }
}

/// A device with its queue and the errors it has reported.
pub struct GpuContext {
    /// The device.
    pub device: wgpu::Device,
    /// Its queue.
    pub queue: wgpu::Queue,
    /// "name (backend, device type)".
    pub adapter: String,
    /// Whether the adapter is a CPU (lavapipe, SwiftShader, WARP).
    pub software: bool,
    errors: Arc<Mutex<Vec<String>>>,
}

/// True when this JS global has `navigator.gpu` (a browser with WebGPU). Node and old browsers
/// have none, and wgpu's WebGPU instance must not be created there (TOOLCHAIN.md: it panics).
#[cfg(target_arch = "wasm32")]
pub fn navigator_has_gpu() -> bool {
    let get = |o: &wasm_bindgen::JsValue, k: &str| {
        js_sys::Reflect::get(o, &k.into()).ok().filter(|v| !v.is_undefined() && !v.is_null())
    };
    get(&js_sys::global().into(), "navigator").and_then(|n| get(&n, "gpu")).is_some()
}

impl GpuContext {
    /// Requests an adapter with compute and a device with the adapter's own limits.
    pub async fn request(options: &GpuOptions) -> Result<Self, GpuError> {
        if options.backends.is_empty() {
            return Err(GpuError::NoAdapter("no GPU backend is enabled".into()));
        }
        #[cfg(target_arch = "wasm32")]
        if !navigator_has_gpu() {
            return Err(GpuError::NoWebGpu);
        }
        let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
        desc.backends = options.backends;
        let instance = wgpu::Instance::new(desc);
        let adapter = instance
            .request_adapter(&wgpu::RequestAdapterOptions {
                power_preference: wgpu::PowerPreference::HighPerformance,
                force_fallback_adapter: false,
                compatible_surface: None,
                ..Default::default()
            })
            .await
            .map_err(|e| GpuError::NoAdapter(e.to_string()))?;
        let info = adapter.get_info();
        let downlevel = adapter.get_downlevel_capabilities();
        if !downlevel.flags.contains(wgpu::DownlevelFlags::COMPUTE_SHADERS) {
            return Err(GpuError::NoAdapter(format!("{} has no compute shaders (WebGL2-class)", info.name)));
        }
        let (device, queue) = adapter
            .request_device(&wgpu::DeviceDescriptor {
                label: Some("rpg360 solver"),
                required_features: wgpu::Features::empty(),
                required_limits: adapter.limits(),
                ..Default::default()
            })
            .await
            .map_err(|e| GpuError::RequestDevice(e.to_string()))?;
        let errors = Arc::new(Mutex::new(Vec::new()));
        let sink = errors.clone();
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            if let Ok(mut v) = sink.lock() {
                v.push(e.to_string());
            }
        }));
        let sink = errors.clone();
        device.set_device_lost_callback(move |reason, message| {
            if let Ok(mut v) = sink.lock() {
                v.push(format!("the GPU device was lost ({reason:?}): {message}"));
            }
        });
        Ok(Self {
            device,
            queue,
            adapter: {
                // Browsers may hide the name; then the vendor or the driver says something.
                let name = [&info.name, &info.driver, &info.vendor.to_string()]
                    .into_iter()
                    .find(|s| !s.is_empty() && s.as_str() != "0")
                    .cloned()
                    .unwrap_or_else(|| "an unnamed adapter".into());
                format!("{name} ({:?}, {:?})", info.backend, info.device_type)
            },
            software: info.device_type == wgpu::DeviceType::Cpu,
            errors,
        })
    }

    /// The first error the device has reported since the last call, if any.
    pub fn take_error(&self) -> Result<(), GpuError> {
        let mut v = self.errors.lock().map_err(|_| GpuError::Failed("error log poisoned".into()))?;
        let first = v.drain(..).next();
        match first {
            Some(e) => Err(GpuError::Failed(e)),
            None => Ok(()),
        }
    }

    /// Copies the first `size` bytes of a MAP_READ buffer to the host once the GPU is done.
    pub async fn read_back(&self, buffer: &wgpu::Buffer, size: u64) -> Result<Vec<u8>, GpuError> {
        let (tx, rx) = oneshot();
        let slice = buffer.slice(..size);
        slice.map_async(wgpu::MapMode::Read, move |r| tx.send(r));
        #[cfg(not(target_arch = "wasm32"))]
        self.device.poll(wgpu::PollType::wait_indefinitely()).map_err(|e| GpuError::Failed(e.to_string()))?;
        let mapped = rx.await;
        self.take_error()?;
        match mapped {
            Some(Ok(())) => {}
            Some(Err(e)) => return Err(GpuError::Failed(format!("reading back a result failed: {e}"))),
            None => return Err(GpuError::Failed("the GPU never answered a readback".into())),
        }
        let bytes = slice.get_mapped_range().map_err(|e| GpuError::Failed(e.to_string()))?.to_vec();
        buffer.unmap();
        Ok(bytes)
    }
}

struct Slot<T> {
    value: Option<T>,
    waker: Option<Waker>,
    closed: bool,
}

/// The sending half of a one-value channel (the map_async callback).
pub struct Sender<T>(Arc<Mutex<Slot<T>>>);
/// The receiving half: a future of the value, `None` if the sender was dropped unused.
pub struct Receiver<T>(Arc<Mutex<Slot<T>>>);

fn oneshot<T>() -> (Sender<T>, Receiver<T>) {
    let slot = Arc::new(Mutex::new(Slot { value: None, waker: None, closed: false }));
    (Sender(slot.clone()), Receiver(slot))
}

impl<T> Sender<T> {
    fn send(self, value: T) {
        if let Ok(mut s) = self.0.lock() {
            s.value = Some(value);
        }
    }
}

impl<T> Drop for Sender<T> {
    fn drop(&mut self) {
        if let Ok(mut s) = self.0.lock() {
            s.closed = true;
            if let Some(w) = s.waker.take() {
                w.wake();
            }
        }
    }
}

impl<T> Future for Receiver<T> {
    type Output = Option<T>;
    fn poll(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<Option<T>> {
        let Ok(mut s) = self.0.lock() else { return Poll::Ready(None) };
        if let Some(v) = s.value.take() {
            return Poll::Ready(Some(v));
        }
        if s.closed {
            return Poll::Ready(None);
        }
        s.waker = Some(cx.waker().clone());
        Poll::Pending
    }
}
